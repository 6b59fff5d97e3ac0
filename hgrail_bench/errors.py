"""Errors that a user can fix: the command line prints them as one line and exits 2."""


class UserError(Exception):
    """Bad input (a config, a path, a run directory) described in one line."""


class ConfigError(UserError):
    """A config that cannot be used; ``str()`` is one line naming the field path."""

    def __init__(self, path: str, message: str) -> None:
        super().__init__(f"{path}: {message}" if path else message)
        self.path = path
