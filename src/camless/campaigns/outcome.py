"""What a campaign's solve came to: the status names, their exit codes, and how a start is told.

The one mapping of the package from an exception to a status name and from a status to an exit
code (the exit codes are camless.errors'). Sweeps, pressure searches and the command line use it.
"""

from __future__ import annotations

from collections.abc import Sequence

from camless.errors import CamlessError, InfeasibleError, InputError, SolverError, ValidationFailed

VALID = "valid"
INVALID = "invalid"  # converged, but the optimum failed validation by exact simulation
ERROR = "error"  # an unexpected exception: a bug
NOT_RUN = "not run"
INTERRUPTED_EXIT_CODE = 130  # a speed that an interrupted run never finished (Ctrl-C)

# exception class -> status name (the first match in this order)
STATUS_OF_ERROR = {
    InfeasibleError: "infeasible",
    SolverError: "solver failure",
    InputError: "bad input",
    ValidationFailed: INVALID,
}

EXIT_CODES = {
    VALID: 0,
    INVALID: ValidationFailed.exit_code,
    ERROR: CamlessError.exit_code,
    NOT_RUN: INTERRUPTED_EXIT_CODE,
    **{name: cls.exit_code for cls, name in STATUS_OF_ERROR.items()},
}


def status_of(err: BaseException) -> str:
    """The status name of an exception: its camless error class's, else ``"error"`` (a bug)."""
    for cls, name in STATUS_OF_ERROR.items():
        if isinstance(err, cls):
            return name
    return ERROR


def exit_code_of(status: str) -> int:
    """The documented exit code of a status name (camless.errors)."""
    return EXIT_CODES[status]


def worst_exit_code(codes: Sequence[int]) -> int:
    """0 if every code is 0; else 1 if any part hit a bug, else the largest code (3 < 4 < 5)."""
    bad = [c for c in codes if c != 0]
    if not bad:
        return 0
    return CamlessError.exit_code if CamlessError.exit_code in bad else max(bad)


def cold_solved(opt) -> bool:
    """Whether one of the optimum's solves started cold (from the step command): a cold start,
    or optimise()'s cold fallback after a warm start that did not validate."""
    return any(not s.get("warm", False) for s in opt.solves)


def iterations(opt) -> int:
    """Ipopt iterations of all the optimum's solves."""
    return int(sum(s["iterations"] for s in opt.solves))
