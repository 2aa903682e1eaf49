"""The one user-facing error type: the CLI prints its message on one line and exits non-zero (status 2)."""


class DynamoError(Exception):
    """A user-facing error: the CLI prints its message on one line and exits non-zero."""
