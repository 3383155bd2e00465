"""The linear algebra under Ipopt: one BLAS thread unless the environment says otherwise, and a
MUMPS pivot tolerance that Ipopt may not raise (docs/optimisation.md, "Solving")."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from camless._threads import BLAS_THREADS, BLAS_THREADS_VAR
from camless.optimisation.transcription import IPOPT_OPTS

PROBE = f"import os, camless; print(os.environ[{BLAS_THREADS_VAR!r}])"
# an Ipopt solve after importing camless, then the process's thread count (Linux /proc)
SOLVE_PROBE = """
import os, camless, casadi as ca
x = ca.SX.sym("x", 2)
opts = {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes"}}
ca.nlpsol("s", "ipopt", {"x": x, "f": ca.sumsqr(x - 1)}, opts)(x0=[0, 0])
print(len(os.listdir("/proc/self/task")))
"""


def _thread_count_after_import(env: dict) -> str:
    out = subprocess.run(
        [sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, check=True
    )
    return out.stdout.strip()


def test_importing_camless_sets_one_blas_thread():
    env = {k: v for k, v in os.environ.items() if k != BLAS_THREADS_VAR}
    assert _thread_count_after_import(env) == BLAS_THREADS == "1"


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc")
def test_an_ipopt_solve_after_importing_camless_starts_no_blas_threads():
    env = {
        k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")
    }
    out = subprocess.run(
        [sys.executable, "-c", SOLVE_PROBE], env=env, capture_output=True, text=True, check=True
    )
    assert int(out.stdout.strip().splitlines()[-1]) == 1


def test_a_thread_count_the_environment_names_is_kept():
    env = dict(os.environ, **{BLAS_THREADS_VAR: "2"})
    assert _thread_count_after_import(env) == "2"


def test_ipopt_may_not_raise_the_mumps_pivot_tolerance():
    assert IPOPT_OPTS["linear_solver"] == "mumps"
    assert IPOPT_OPTS["mumps_pivtolmax"] == IPOPT_OPTS["mumps_pivtol"] == 1e-4
