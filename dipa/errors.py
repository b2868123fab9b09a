"""The one exception type for user mistakes: the CLI prints its message as one line."""


class UserInputError(Exception):
    """Bad input from a user (file, column, spec, option): what was wrong, where, how to fix."""
