"""The one exception type for bad user input: the CLI prints it and exits 2, no traceback."""


class UserError(Exception):
    """A problem with what the user asked for (a file, an option, a value), stated plainly."""


def as_user_error(exc: BaseException) -> UserError | None:
    """An error that comes from what the user gave (a path that cannot be written, a damaged
    database file, input nested too deeply to read) stated in one line; None for anything else.
    The CLI's last line of defence: the commands check what they can first."""
    import sqlite3

    if isinstance(exc, UserError):
        return exc
    if isinstance(exc, BrokenPipeError):  # the reader of our output has gone: not the user's input
        return None
    if isinstance(exc, OSError):
        where = f"{exc.filename}: " if exc.filename else ""
        return UserError(f"{where}{exc.strerror or exc}")
    if isinstance(exc, sqlite3.DatabaseError):
        return UserError(f"the database cannot be read ({exc}): restore its last good copy, or save "
                         "what is readable with `sqlite3 FILE .recover | sqlite3 NEW.db`")
    if isinstance(exc, RecursionError):
        return UserError("the input is nested too deeply to read")
    return None
