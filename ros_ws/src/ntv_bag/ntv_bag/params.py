"""A node's parameters as the fields of a frozen dataclass: default, text and range together.

Each field is declared with :func:`param`; :func:`ntv_bag.node_main.declare_record`
builds the ``ParameterDescriptor`` (description with the unit, ``floating_point_range`` or
``integer_range``, ``read_only`` unless the field may change at run time) from the field's
metadata, and the record's ``__post_init__`` calls :func:`check_ranges`, so the bounds a
node declares are the bounds its unit tests check (STYLE.md, Nodes). A change by
``ros2 param set`` builds a new record with ``dataclasses.replace``: the same checks,
refused with their one-line reason. Used by every node.
"""
from __future__ import annotations

from dataclasses import field, fields
import math
from typing import Any, TypeVar

T = TypeVar('T')


def param(default: T, description: str, lo: float | None = None,
          hi: float | None = None, *, runtime: bool = False) -> T:
    """A dataclass field with its parameter description, for a number [lo, hi], and
    whether ``ros2 param set`` may change it while the node runs (``runtime``)."""
    metadata: dict[str, Any] = {'description': description, 'runtime': runtime}
    if lo is not None and hi is not None:
        metadata['range'] = (lo, hi)
    return field(default=default, metadata=metadata)


def check_ranges(record: Any, error: type[Exception]) -> None:
    """Raise ``error`` naming the first field (in order) of the wrong type or not finite
    within its range."""
    for f in fields(record):
        v = getattr(record, f.name)
        kind = type(f.default)
        if kind is float and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        if not isinstance(v, kind) or (kind is int and isinstance(v, bool)):
            raise error(f'{f.name} must be {kind.__name__}, got {v!r}')
        if 'range' in f.metadata:
            lo, hi = f.metadata['range']
            x = float(getattr(record, f.name))
            if not (math.isfinite(x) and lo <= x <= hi):
                raise error(f'{f.name} must be in [{lo}, {hi}], got {v}')
