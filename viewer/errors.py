"""Errors that the command line reports as one line and exit status 2 (bad input)."""


class UserError(Exception):
    """Bad input from the user: a bad argument, a missing or corrupt file.

    The CLI prints ``dynlight: error: <message>`` on stderr and exits with status 2.
    """


def first_line(exc: BaseException) -> str:
    """The first non-empty line of ``exc``'s message, stripped, or its type's name where it has
    none: how a library's multi-line error (a parser's, a driver's) fits into one line of ours."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    return lines[0] if lines else type(exc).__name__
