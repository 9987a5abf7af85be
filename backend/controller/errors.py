"""Domain exceptions of the controller library (they subclass the builtins they refine),
and the parameter checks that raise them."""

import math


class ControllerParameterError(ValueError):
    """A controller parameter is outside its meaningful range (raised at construction)."""


class ControllerInputError(ValueError):
    """A measurement or score handed to a controller is not finite or not in its domain."""


def require_positive(
    name: str, value: float, unit: str = "", *, error: type[ValueError] = ControllerParameterError
) -> float:
    """``value`` as a float if it is finite and > 0; else ``error`` naming ``name`` (and unit)."""
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise error(f"{name} must be finite and > 0{' ' + unit if unit else ''}, got {value!r}")
    return v


def require_nonnegative(
    name: str, value: float, unit: str = "", *, error: type[ValueError] = ControllerParameterError
) -> float:
    """``value`` as a float if it is finite and >= 0; else ``error`` naming ``name``."""
    v = float(value)
    if not (math.isfinite(v) and v >= 0.0):
        raise error(f"{name} must be finite and >= 0{' ' + unit if unit else ''}, got {value!r}")
    return v


def require_count(name: str, value: int, minimum: int = 1) -> int:
    """``value`` if it is an int (not a bool) >= ``minimum``; else ControllerParameterError."""
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ControllerParameterError(f"{name} must be an int >= {minimum}, got {value!r}")
    return value
