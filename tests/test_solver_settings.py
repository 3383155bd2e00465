"""The linear algebra under Ipopt: one BLAS thread unless the environment says otherwise, and a
MUMPS pivot tolerance that Ipopt may not raise (docs/optimisation.md, "Solving")."""

import os
import subprocess
import sys

from camless._threads import BLAS_THREADS, BLAS_THREADS_VAR
from camless.optimisation.transcription import IPOPT_OPTS

PROBE = f"import os, camless; print(os.environ[{BLAS_THREADS_VAR!r}])"


def _thread_count_after_import(env: dict) -> str:
    out = subprocess.run(
        [sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, check=True
    )
    return out.stdout.strip()


def test_importing_camless_sets_one_blas_thread():
    env = {k: v for k, v in os.environ.items() if k != BLAS_THREADS_VAR}
    assert _thread_count_after_import(env) == BLAS_THREADS == "1"


def test_a_thread_count_the_environment_names_is_kept():
    env = dict(os.environ, **{BLAS_THREADS_VAR: "2"})
    assert _thread_count_after_import(env) == "2"


def test_ipopt_may_not_raise_the_mumps_pivot_tolerance():
    assert IPOPT_OPTS["linear_solver"] == "mumps"
    assert IPOPT_OPTS["mumps_pivtolmax"] == IPOPT_OPTS["mumps_pivtol"] == 1e-4
