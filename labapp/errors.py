"""The base of every error a user can cause and fix: the CLI prints it as one sentence."""


class UserError(ValueError):
    """Bad input (a setting, a file, an option); the message says what to change."""
