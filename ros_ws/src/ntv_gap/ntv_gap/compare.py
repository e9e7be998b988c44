"""The paper's verification (seed 000 section VI), end to end, over one bag.

measured accelerations and theta_d -> 3 Hz low-pass -> (6)-(13), (F1)-(F19) -> ground
forces -> the roll-plane model driven by theta_d and those forces -> simulated roll of
m_b1 and m_b2 -> against the roll the IMUs measured (Figs. 19-22); the model also gives
the torque at J_r,d (Figs. 23-24) and the reactions at J2 (Figs. 25-26).

The roll model takes theta_d (filtered) at J_r,d and the lateral ground forces of the
estimator at the tires ((D3): F_j,x = F_cj,x); the vertical tire forces come from its own
tire model (D1)-(D2), as in the paper. The recording comes in through the ingestion layer
(one grid, bad samples out); the vehicle file gives the model, the IMU mountings (the
measured roll is the roll of each IMU's body, its mounting turned back,
:mod:`ntv_estimation.mounting`) and the potentiometer's calibration.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from ntv_estimation import mounting, pipeline
from ntv_ingest.recording import Recording
from ntv_sim import ipm_sim, vehicle
from ntv_sim.model.motion import VehicleMotion
from ntv_sim.sensors.models import rpy_quaternion

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Comparison:
    name: str
    t: Array
    measured_roll: Array          # (N, 2) m_b1, m_b2 from the IMU orientations
    model_roll: Array             # (N, 2)
    theta_d_filtered: Array
    speed_mps: float
    tilted: bool
    model: VehicleMotion

    @property
    def error(self) -> Array:
        return self.model_roll - self.measured_roll

    def summary(self) -> dict:
        e = self.error
        names = ('m_b1', 'm_b2')
        return {
            'bag': self.name, 'speed_mps': self.speed_mps,
            'tilt': 'driver' if self.tilted else 'none',
            'rms_roll_rad': {n: float(np.sqrt(np.mean(e[:, i] ** 2))) for i, n in enumerate(names)},
            'max_abs_roll_error_rad': {n: float(np.abs(e[:, i]).max())
                                       for i, n in enumerate(names)},
            'max_abs_measured_roll_rad': {n: float(np.abs(self.measured_roll[:, i]).max())
                                          for i, n in enumerate(names)},
            'max_abs_tilt_torque_Nm': float(np.abs(self.model.tilt_torque).max()),
            'max_abs_j2_reaction_N': [float(v) for v in
                                      np.abs(np.asarray(self.model.extra['j2_reaction_on_m_b1'])
                                             ).max(0)],
        }


def compare(rec: Recording, v: vehicle.Vehicle | None = None, zero_phase: bool = False
            ) -> Comparison:
    """The verification of one recording with the vehicle ``v`` (default the paper's)."""
    v = v or vehicle.load()
    s = rec.streams
    imus = {i.name: i for i in s.imus}
    if set(imus) != {'chassis', 'body'}:
        raise ValueError(f'{rec.path}: the IPM verification needs both IMUs, found '
                         f'{sorted(imus)}')
    est = pipeline.estimate_bag_arrays(s.t, imus['chassis'], imus['body'], s.tilt,
                                       method='paper', zero_phase=zero_phase, vehicle=v)
    speed = float(np.mean(s.odom_speed))
    cfg = ipm_sim.RunConfig.for_record(s.t, speed)
    t_half = cfg.t_half
    lateral = np.interp(t_half, s.t, est.force[:, :, 1].sum(1))
    motion = ipm_sim.make_simulator(v.model, cfg, inputs={
        'theta': ipm_sim.sampled_tilt(s.t, est.theta_d, t_half), 'lateral': lateral}).run()
    if not motion.status.ok:
        raise ValueError(f'{rec.path}: the roll model driven by these inputs '
                         f'{motion.status.line()}')
    frames = mounting.frames(v)
    measured = np.column_stack([
        rpy_quaternion(frames[k].body_rows(pipeline.imu_array(imus[k]))[:, :4])[:, 0]
        for k in ('chassis', 'body')])
    theta = v.potentiometer.theta_d(s.tilt)
    return Comparison(Path(rec.path).name, s.t, measured, motion.body_roll[:measured.shape[0]],
                      est.theta_d, speed, bool(np.abs(theta).max() > 0.03), motion)


def plot(c: Comparison, out_dir: str | Path) -> list[Path]:
    """Figures like the paper's: roll model vs measured (Figs. 19-22), torque at J_r,d
    (Figs. 23-24), reactions at J2 (Figs. 25-26). Returns the PNG paths."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    mode = 'with tilting' if c.tilted else 'without tilting'
    fig, axes = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
    for i, (ax, body) in enumerate(zip(axes[:2], ('m_b1 (chassis)', 'm_b2 (driver, frame)'))):
        ax.plot(c.t, np.degrees(c.measured_roll[:, i]), color='0.3', lw=1.0,
                label='measured (IMU)')
        ax.plot(c.t, np.degrees(c.model_roll[:, i]), color='tab:red', lw=1.4, label='model')
        ax.set_ylabel(f'roll of {body} (deg)')
        ax.grid(alpha=0.3)
        ax.legend(loc='upper right')
    e = np.degrees(c.error)
    axes[2].plot(c.t, e[:, 0], label='m_b1')
    axes[2].plot(c.t, e[:, 1], label='m_b2')
    axes[2].set_ylabel('model - measured (deg)')
    axes[2].set_xlabel('time (s)')
    axes[2].grid(alpha=0.3)
    axes[2].legend(loc='upper right')
    fig.suptitle(f'{c.name}: roll at {c.speed_mps:.1f} m/s {mode} (cf. seed 000 Figs. 19-22)')
    fig.tight_layout()
    roll_png = out / f'{c.name}_roll.png'
    fig.savefig(roll_png, dpi=110)
    plt.close(fig)

    m = c.model
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    axes[0].plot(m.t, m.lateral_acceleration, color='tab:blue')
    axes[0].set_ylabel('lateral accel.\ninput (m/s^2)')
    axes[1].plot(m.t, m.tilt_torque, color='tab:purple')
    axes[1].set_ylabel('torque on m_b1\nat J_r,d (N m)')
    j2 = np.asarray(m.extra['j2_reaction_on_m_b1'])
    axes[2].plot(m.t, j2[:, 0], label='x-dir force (lateral)')
    axes[2].plot(m.t, j2[:, 1], label='y-dir force (vertical)')
    axes[2].set_ylabel('reaction on m_b1\nat J2 (N)')
    axes[2].set_xlabel('time (s)')
    axes[2].legend(loc='upper right')
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(f'{c.name}: model torque at J_r,d and reactions at J2, {c.speed_mps:.1f} m/s '
                 f'{mode} (cf. Figs. 23-26)')
    fig.tight_layout()
    torque_png = out / f'{c.name}_torque_j2.png'
    fig.savefig(torque_png, dpi=110)
    plt.close(fig)
    return [roll_png, torque_png]
