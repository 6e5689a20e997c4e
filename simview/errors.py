"""The one exception type for a user's mistake (bad input, missing file, impossible parameter).

The CLI turns a :class:`SimViewError` into one clear line on stderr and exit status 2;
anything else is a bug and keeps its traceback.
"""


class SimViewError(Exception):
    """A user-facing error: what went wrong, where, and how to fix it, in one line."""
