"""Errors that the command line reports as one line and exit status 2 (bad input)."""


class UserError(Exception):
    """Bad input from the user: a bad argument, a missing or corrupt file.

    The CLI prints ``dynlight: error: <message>`` on stderr and exits with status 2.
    """


def first_line(exc: BaseException) -> str:
    """The first non-empty line of an exception's message, or its type's name where it has none."""
    return (str(exc).strip().splitlines() or [type(exc).__name__])[0]
