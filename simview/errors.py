"""The one exception type for a user's mistake (bad input, missing file, impossible parameter).

The CLI turns a :class:`SimViewError` into one clear line on stderr and exit status 2;
anything else is a bug and keeps its traceback.
"""


class SimViewError(Exception):
    """A user-facing error: what went wrong, where, and how to fix it, in one line.

    A message that quotes a library's multi-line text (pyarrow, torch) is folded onto one line,
    so that every caller's message stays one line however it was built.
    """

    def __init__(self, message: object = "") -> None:
        """Keep ``message`` with its line breaks folded into single spaces."""
        text = str(message)
        if "\n" in text or "\r" in text:
            text = " ".join(part.strip() for part in text.splitlines() if part.strip())
        super().__init__(text)
