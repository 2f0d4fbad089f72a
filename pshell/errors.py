"""User-facing errors.

:class:`InputError` carries a one-line message saying what was wrong and what
is allowed; the CLI prints it (on every rank's behalf, once) and exits with a
non-zero code without a traceback.  :class:`SolveError` is a solve that failed on
good input (exit code 3).
"""


class InputError(ValueError):
    """Invalid user input (parameters, mesh files, configuration)."""


class SolveError(RuntimeError):
    """Newton did not converge."""
