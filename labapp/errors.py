"""The base of every error a user can cause and fix: the CLI prints it as one sentence."""


class UserError(ValueError):
    """Bad input (a setting, a file, an option); the message says what to change."""


class ConfigError(UserError):
    """A set-up value that is not allowed: the message is one sentence, and `field` (its
    dotted TOML path, e.g. ranging.chirp.f_start_hz), `value` and `allowed` let a form mark
    the field without reading the sentence."""

    def __init__(self, message: str, field: str | None = None, value: object = None,
                 allowed: object = None) -> None:
        super().__init__(message)
        self.field, self.value, self.allowed = field, value, allowed


class Stopped(KeyboardInterrupt):
    """SIGTERM or SIGHUP (its name the message): the command stops as Ctrl-C stops it, by
    the same clean-up (a KeyboardInterrupt), and says which signal stopped it."""

    def __init__(self, signum: int) -> None:
        import signal

        super().__init__(signal.Signals(signum).name)
        self.signum = signum
