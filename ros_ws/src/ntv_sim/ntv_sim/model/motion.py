"""The motion record every vehicle model hands to the sensor models and the bag writer.

Each model (IPM roll-plane multibody, trike switching model, Flue 6-DOF) integrates its
own equations, then reports its motion at the sensor rate in this one shape, so that the
IMU and potentiometer models, ``/ntv/sim/truth`` and the bags are written once.

Frames (CONTRACT.md): the road frame is REP 103 at the vehicle: x forward along the path,
y left, z up. Roll is positive when the body leans to its right (rotation about +x).
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from ntv_sim.validity import RunStatus

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class BodyMotion:
    """Kinematics of one IMU mounting point, sampled at the times ``t`` of the motion.

    ``orientation_rpy`` is roll, pitch, yaw (rad) of the sensor frame (the body's frame
    turned by the IMU's mounting) relative to the gravity-aligned world frame (yaw
    measured from the world x axis, ZYX convention).
    ``angular_velocity`` (rad/s) and ``acceleration`` (m/s^2, inertial acceleration of the
    mounting point, gravity NOT included) are expressed in the world frame; the IMU model
    rotates them into the sensor frame and adds gravity to form specific force.
    """

    name: str
    orientation_rpy: Array          # (N, 3) rad
    angular_velocity: Array         # (N, 3) rad/s, world frame
    acceleration: Array             # (N, 3) m/s^2, world frame, without gravity


@dataclass(frozen=True)
class VehicleMotion:
    """What a vehicle model reports at the sensor rate (arrays of length N)."""

    model: str                      # "ipm" | "trike" | "flue"
    t: Array                        # (N,) s, sim time
    imus: tuple[BodyMotion, ...]    # one per IMU topic, in the order of the model's topics
    tilt_angle: Array               # (N,) rad, potentiometer quantity (ipm: theta_d)
    tilt_rate: Array                # (N,) rad/s
    steering: Array                 # (N,) rad, front steering angle, + to the left
    speed: Array                    # (N,) m/s, forward speed
    position: Array                 # (N, 2) m, world x, y of the reference point
    yaw: Array                      # (N,) rad, heading of the path
    body_names: tuple[str, ...]     # bodies whose roll the paper plots
    body_roll: Array                # (N, len(body_names)) rad, + leaning right
    body_roll_rate: Array           # (N, len(body_names)) rad/s
    tire_names: tuple[str, ...]
    tire_normal_force: Array        # (N, len(tire_names)) N, >= 0
    tire_lateral_force: Array       # (N, len(tire_names)) N, + to the left
    tilt_torque: Array              # (N,) N m, torque at the tilt joint on the chassis
    lateral_acceleration: Array     # (N,) m/s^2, path lateral acceleration, + left
    max_constraint_violation: float = 0.0
    extra: dict[str, object] = field(default_factory=dict)  # model-specific results
    status: RunStatus = field(default_factory=RunStatus)    # how the run ended

    def until(self, n: int, status: RunStatus) -> VehicleMotion:
        """The first ``n`` samples, ended with ``status`` (a run that stopped there)."""
        size = self.t.size

        def cut(v: Any) -> Any:
            return v[:n] if isinstance(v, np.ndarray) and v.ndim and v.shape[0] == size else v
        changes: dict[str, Any] = {
            f.name: cut(getattr(self, f.name)) for f in fields(self)
            if f.name not in ('imus', 'extra', 'status')}
        changes['imus'] = tuple(BodyMotion(b.name, *(cut(a) for a in (
            b.orientation_rpy, b.angular_velocity, b.acceleration))) for b in self.imus)
        changes['extra'] = {k: cut(v) for k, v in self.extra.items()}
        return replace(self, **changes, status=status)
