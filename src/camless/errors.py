"""User-facing errors, each with one message and a documented exit code.

Exit codes (also in README.md):
  0  success (a validated optimum, or a finished simulation)
  2  bad input: problem file, command-line option or current table
  3  infeasible request (no lift fits the window at this supply pressure, limits too tight)
  4  solver failure (Ipopt gave up after the retry strategy, or the integrator failed)
  5  the optimum failed validation by exact simulation
  130 interrupted (Ctrl-C)
"""

from __future__ import annotations


class CamlessError(Exception):
    """Base class: `str(err)` is the whole message shown to the user."""

    exit_code = 1
    # the Ipopt calls behind a solver's verdict (status, iterations, wall_s), when known
    attempts: tuple = ()

    def __init__(self, what: str, where: str | None = None, hint: str | None = None):
        self.what, self.where, self.hint = what, where, hint
        parts = [what if where is None else f"{where}: {what}"]
        if hint:
            parts.append(f"Try: {hint}")
        super().__init__("\n".join(parts))


class InputError(CamlessError):
    """A problem file, a command-line value or a current table is wrong."""

    exit_code = 2


class InfeasibleError(CamlessError):
    """The request cannot be met by any current profile (with the figure behind it)."""

    exit_code = 3


class SolverError(CamlessError):
    """Ipopt or the integrator failed even after the retry strategy."""

    exit_code = 4


class ValidationFailed(CamlessError):
    """The optimum did not survive the exact simulation."""

    exit_code = 5
