"""Errors that reach the user as one clear line (file, line or field named)."""


class InputError(ValueError):
    """Bad user input: a file, a line of it, a field, an option.

    The message must name where the problem is, e.g.
    ``aces.clf:1203: FLASER expects 180 ranges, got 179``.
    The CLI prints it as one line and exits non-zero.
    """
