"""Errors meant for the person at the keyboard: one line, what was wrong, where, what to do."""


class UserError(Exception):
    """Bad input from the user (arguments, config, store); the CLI prints it as one line."""
