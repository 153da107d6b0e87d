"""Errors a user can cause. The CLI prints their message as one line and exits with code 2."""


class RvzError(Exception):
    """Bad input or a refused operation; `str(error)` is a complete one-line message."""
