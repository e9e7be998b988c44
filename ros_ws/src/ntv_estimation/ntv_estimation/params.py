"""A node's parameters as the fields of a frozen dataclass: default, text and range together.

Each field is declared with :func:`param`; the node builds the ``ParameterDescriptor``
(description with the unit, ``floating_point_range``) from the field's metadata, and the
record's ``__post_init__`` calls :func:`check_ranges`, so the bounds a node declares are
the bounds its unit tests check (STYLE.md, Nodes). Used by the estimator's parameters
and by the tilt controller's gains (ntv_control depends on this package already).
"""
from __future__ import annotations

from dataclasses import field, fields
import math
from typing import Any, TypeVar

T = TypeVar('T')


def param(default: T, description: str, lo: float | None = None,
          hi: float | None = None) -> T:
    """A dataclass field with its parameter description and, for a number, [lo, hi]."""
    metadata: dict[str, Any] = {'description': description}
    if lo is not None and hi is not None:
        metadata['range'] = (lo, hi)
    return field(default=default, metadata=metadata)


def check_ranges(record: Any, error: type[Exception]) -> None:
    """Raise ``error`` naming the first field (in order) not finite within its range."""
    for f in fields(record):
        if 'range' in f.metadata:
            lo, hi = f.metadata['range']
            v = getattr(record, f.name)
            if not (math.isfinite(v) and lo <= v <= hi):
                raise error(f'{f.name} must be in [{lo}, {hi}], got {v}')
