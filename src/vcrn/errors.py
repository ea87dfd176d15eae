"""Errors for bad input: the CLI prints their message as one line and exits non-zero."""


class InputError(ValueError):
    """A file or argument the program cannot use; the message names the file and the problem."""
