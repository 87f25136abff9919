"""Errors the user sees as one line (the CLIs print `error: <message>` and exit 2)."""


class SelfdError(Exception):
    """A user-facing problem: bad input, missing file, unknown name. Message names the file."""
