"""The one exception type for bad user input: the CLI prints it and exits 2, no traceback."""


class UserError(Exception):
    """A problem with what the user asked for (a file, an option, a value), stated plainly."""
