"""Errors of ntv_estimation: each subclasses ValueError so callers can catch either."""


class EstimationError(ValueError):
    """Base class of every error this package raises on purpose."""


class ConfigError(EstimationError):
    """A parameter or vehicle-data value is missing or impossible."""


class InputError(EstimationError):
    """Measured arrays of the wrong shape, length or type."""
