"""User-facing errors.

:class:`InputError` carries a one-line message saying what was wrong and what
is allowed; the CLI prints it (on every rank's behalf, once) and exits with a
non-zero code without a traceback.
"""


class InputError(ValueError):
    """Invalid user input (parameters, mesh files, configuration)."""
