"""What a run can represent, and where a run stops representing it.

A model holds only while its assumptions do. The IPM roll-plane model keeps its tires on
a road it cannot leave and rolls about their contacts; once both side tires are off the
ground, or the chassis has rolled past the angle where the mass centre passes over the
outer contact, the vehicle has rolled over and the equations no longer describe it. A
step whose constraints lose rank, or a state that is no longer finite, has left the
model's validity. The run then ends there with a :class:`RunStatus`: its name, the time
of the first sample that departs, and the reason in words.

The rollover angle is the static one of a rigid vehicle, atan(half track / mass-centre
height) (the static stability factor; Gillespie, Fundamentals of Vehicle Dynamics, 1992,
ch. 9): a chassis rolled beyond it does not come back on its own.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]
STATUSES = ('ok', 'rolled_over', 'left_model_validity')


@dataclass(frozen=True)
class RunStatus:
    """How a run ended: ``ok`` (to its end) or the first departure from the model."""

    status: str = 'ok'
    t_s: float | None = None       # time of the first sample that departs, s
    reason: str = ''

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f'status must be one of {STATUSES}, got {self.status!r}')

    @property
    def ok(self) -> bool:
        return self.status == 'ok'

    def as_dict(self) -> dict[str, Any]:
        """The JSON keys of ``ntv sim`` and the values on sim_node's /diagnostics."""
        return {'status': self.status, 'status_t_s': self.t_s, 'status_reason': self.reason}

    def line(self) -> str:
        """One line for a person."""
        return ('ran to the end' if self.ok
                else f'{self.status} at t = {self.t_s:.2f} s: {self.reason}')


def static_rollover_angle(half_track_m: float, com_height_m: float) -> float:
    """atan(t / 2h), rad (see the module docstring)."""
    return math.atan2(half_track_m, com_height_m)


def first_departure(t: Array, roll: Array, normal_force: Array, rollover_angle_rad: float,
                    roll_name: str, side_tires: tuple[int, ...] = (),
                    tire_names: tuple[str, ...] = ()) -> tuple[int, RunStatus] | None:
    """The first sample (index, status) where the motion departs, or None.

    ``roll`` (N,): the chassis roll, rad; ``normal_force`` (N, nt): tire normal forces,
    N; ``side_tires``: the columns of the tires on the vehicle's sides (none: not
    checked).
    """
    bad = ~(np.isfinite(roll) & np.all(np.isfinite(normal_force), axis=1))
    lifted = np.zeros(bad.shape, bool)
    if side_tires:
        lifted = np.all(normal_force[:, list(side_tires)] <= 0.0, axis=1)
    with np.errstate(invalid='ignore'):
        beyond = np.abs(roll) > rollover_angle_rad
    events = bad | lifted | beyond
    if not events.any():
        return None
    i = int(np.argmax(events))
    if bad[i]:
        status = RunStatus('left_model_validity', float(t[i]), 'the state is no longer finite')
    elif lifted[i]:
        names = ', '.join(tire_names[k] for k in side_tires)
        status = RunStatus('rolled_over', float(t[i]),
                           f'every side tire ({names}) is off the ground')
    else:
        status = RunStatus('rolled_over', float(t[i]),
                           f'{roll_name} rolled {float(roll[i]):+.3f} rad, beyond the '
                           f'rollover angle {rollover_angle_rad:.3f} rad')
    return i, status
