"""Errors that the command line reports as one line and exit status 2 (bad input)."""


class UserError(Exception):
    """Bad input from the user: a bad argument, a missing or corrupt file.

    The CLI prints ``dynlight: error: <message>`` on stderr and exits with status 2.
    """
