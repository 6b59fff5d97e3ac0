"""Errors that a user can fix: the command line prints them as one line and exits 2."""


class UserError(Exception):
    """Bad input (a config, a path, a run directory) described in one line."""
