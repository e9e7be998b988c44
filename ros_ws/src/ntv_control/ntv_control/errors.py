"""Errors of ntv_control: each subclasses ValueError, so callers may catch either."""


class ControlError(ValueError):
    """Base of the package's errors."""


class GainError(ControlError):
    """Gains or limits out of range, or a loop that the motor model makes unstable."""


class InputError(ControlError):
    """An input sample that is not what the controller expects (shape, finiteness)."""
