"""Errors with a home of their own, so that any module can raise them without importing more."""


class UserError(Exception):
    """An error of the user's making (a config, a missing key or archive, a refused resume, no
    sandbox): its message says what is wrong and how to fix it, so the ``clo`` command prints it
    alone, without a traceback, and exits with :data:`USER_ERROR_STATUS`."""


class ConfigError(UserError, ValueError):
    """A config value that cannot run, with a message that says how to fix it."""


#: the exit status of ``clo`` after a user error (Hydra's for a bug is 1)
USER_ERROR_STATUS = 2


def is_user_error(exc: BaseException) -> bool:
    """A :class:`UserError`, or an exception whose ``by_user`` says it is one (an LLM session that
    stopped for a missing key is; one that stopped on a provider outage is not)."""
    return isinstance(exc, UserError) or bool(getattr(exc, "by_user", False))
