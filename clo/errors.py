"""Errors with a home of their own, so that any module can raise them without importing more."""


class ConfigError(ValueError):
    """A config value that cannot run, with a message that says how to fix it."""
