"""Errors that are the user's to fix: main.py prints them as one line, no traceback."""


class UserError(Exception):
    """Bad input from a person: a file, a flag, an ID. The message says what and where."""


class ConfigError(UserError, ValueError):
    """A configuration value is invalid; the message names the field."""
