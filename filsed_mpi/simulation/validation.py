"""``ConfigError`` and the checks that ``SimulationConfig.validate()`` and the scenes share."""
import math

#: Most beads of one filament (the range of ``N``).
MAX_BEADS_PER_FILAMENT = 1000


class ConfigError(ValueError):
    """A parameter outside its allowed range: ``field`` names it, ``message`` says why
    (``str(error)`` is ``"field: message"``)."""

    def __init__(self, field: str, message: str):
        super().__init__(f"{field}: {message}")
        self.field, self.message = field, message


def choice(field: str, value, allowed: tuple) -> None:
    if value not in allowed:
        raise ConfigError(field, f"must be one of {', '.join(map(str, allowed))} (got {value!r})")


def in_range(field: str, value, low: float, high: float, reason: str = "") -> None:
    positive(field, value)
    if not low <= value <= high:
        raise ConfigError(field, f"must be in [{low:g}, {high:g}] (got {value!r})" + reason)


def positive(field: str, value) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(field, f"must be a number > 0 (got {value!r})")
    if not math.isfinite(value) or value <= 0:
        raise ConfigError(field, f"must be a finite number > 0 (got {value!r})")


def is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)
