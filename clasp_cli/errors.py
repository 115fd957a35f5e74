"""The one error type the CLI turns into a single stderr line and exit code 2."""


class ClaspError(Exception):
    """A bad input or a failed precondition that the user can fix; never a bug."""
