"""Exception types shared by every stage."""


class InputError(ValueError):
    """Bad user input: a file, field or value that is not what a stage expects.

    The message always names the offending file (or table, or parameter), the
    field and what was expected, so that it can be shown to the user verbatim.
    """
