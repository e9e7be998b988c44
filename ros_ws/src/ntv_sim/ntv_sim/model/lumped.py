"""What the trike and Flue models share: their parameter files, six-point mass clusters,
the fixed-step RK4 and the check of the output rate.

Both models represent each rigid body by six point masses, m/6 at +/- d_x, d_y, d_z along
its principal axes from its mass centre; the cluster has the body's mass, mass centre and
principal inertias exactly when 2 (m/6) d_x^2 = (I_yy + I_zz - I_xx) / 2, and so on.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
import math
from pathlib import Path
from typing import Any

import numba
import yaml


def read_parameters(path: Path, names: Sequence[str], what: str,
                    convert: Callable[[Any], Any]) -> dict[str, Any]:
    """The ``value`` of every entry ``{value: x, provenance: '...'}`` under ``parameters``
    of a YAML file, through ``convert``: each of ``names`` must be there, nothing else
    (``what`` names the model in the messages)."""
    with open(path, encoding='utf-8') as fh:
        raw = yaml.safe_load(fh)
    if not isinstance(raw, dict) or not isinstance(raw.get('parameters'), dict):
        raise ValueError(f"{path}: expected a mapping with key 'parameters'")
    entries = raw['parameters']
    values: dict[str, Any] = {}
    for name in names:
        if name not in entries:
            raise ValueError(f'{path}: missing {what} parameter {name!r}')
        e = entries[name]
        if not isinstance(e, dict) or 'value' not in e or 'provenance' not in e:
            raise ValueError(f'{path}: {what} parameter {name!r} needs value and provenance')
        values[name] = convert(e['value'])
    extra = set(entries) - set(values)
    if extra:
        raise ValueError(f'{path}: unknown {what} parameter {sorted(extra)[0]!r}')
    return values


def check_inertias(what: str, names: Sequence[str], inertias: Sequence[float]) -> None:
    """A six-point cluster exists only if the principal inertias obey the triangle
    inequality (each d^2 above must be >= 0)."""
    for k, name in enumerate(names):
        if inertias[k] > inertias[(k + 1) % 3] + inertias[(k + 2) % 3]:
            raise ValueError(f'{what} parameter {name!r} violates the triangle inequality '
                             f'of inertias')


def cluster_offsets(mass_kg: float, ixx: float, iyy: float, izz: float
                    ) -> tuple[float, float, float]:
    """d_x, d_y, d_z (m) of the six-point cluster of a body (module docstring)."""
    a = (0.5 * (iyy + izz - ixx), 0.5 * (ixx + izz - iyy), 0.5 * (ixx + iyy - izz))
    dx, dy, dz = (math.sqrt(3.0 * ak / mass_kg) for ak in a)
    return dx, dy, dz


def steps_per_sample(dt_s: float, sample_rate_hz: float) -> int:
    """Integration steps per output sample; the output period must be a whole number of
    steps."""
    if not (math.isfinite(dt_s) and 0.0 < dt_s <= 0.01):
        raise ValueError(f'dt_s must be in (0, 0.01] s, got {dt_s!r}')
    if not (math.isfinite(sample_rate_hz) and sample_rate_hz > 0.0):
        raise ValueError(f'sample_rate_hz must be > 0, got {sample_rate_hz!r}')
    n_sub = round(1.0 / (sample_rate_hz * dt_s))
    if n_sub < 1 or abs(n_sub * dt_s * sample_rate_hz - 1.0) > 1e-9:
        raise ValueError(f'sample_rate_hz must divide 1/dt_s, got {sample_rate_hz} Hz '
                         f'with dt {dt_s} s')
    return n_sub


def rk4_stepper(rhs: Callable[..., None]) -> Callable[..., Any]:
    """A compiled classical RK4 step for the compiled right-hand side
    ``rhs(s, t, ds, out, *args)`` (``ds`` receives s', ``out`` its diagnostics).

    The step is ``step(s, t, dt, k, out, *args) -> s(t + dt)``, ``k`` a (4, len(s)) work
    array of the stages; ``out`` is left with the diagnostics of the last stage.
    """
    @numba.njit(cache=True)
    def step(s, t, dt, k, out, *args):
        rhs(s, t, k[0], out, *args)
        rhs(s + 0.5 * dt * k[0], t + 0.5 * dt, k[1], out, *args)
        rhs(s + 0.5 * dt * k[1], t + 0.5 * dt, k[2], out, *args)
        rhs(s + dt * k[2], t + dt, k[3], out, *args)
        return s + dt / 6.0 * (k[0] + 2.0 * k[1] + 2.0 * k[2] + k[3])
    return step
