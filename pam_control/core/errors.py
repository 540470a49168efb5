"""Errors raised by the core. Nodes catch them; the core never logs."""


class ConfigError(ValueError):
    """A configuration is missing a key, has an unknown or mistyped key, or a value out of range.

    Args:
        key: dotted path of the offending key, e.g. ``controller.gains.c1``.
        reason: what is wrong with it.
    """

    def __init__(self, key: str, reason: str) -> None:
        self.key = key
        self.reason = reason
        super().__init__(f'{key}: {reason}' if key else reason)

    def __reduce__(self) -> tuple[type, tuple[str, str]]:
        # picklable as itself: a process pool's worker raises it to the caller (pickle's
        # default passes the message alone, and __init__ needs both)
        return (type(self), (self.key, self.reason))


class NumericalError(ArithmeticError):
    """A non-finite value reached a place where it cannot be used (input or state)."""
