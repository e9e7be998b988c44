"""The closed tilt loop in one process: simulator, (estimator,) controller, no DDS.

The simulator side is :class:`ntv_sim.live.LiveRun`, which yields exactly the messages
``sim_node`` publishes (same seed, same sensor errors); the controller side is the same
:class:`~.laws.TiltController` core the node runs, fed the same fields in the same
order; the ``zero_torque`` law gets its ground forces from
:class:`ntv_estimation.pipeline.OnlineEstimator` (the core of ``estimator_node``). So
this loop and the three-process DDS loop differ only in message timing (the DDS loop
may miss a sample's command by one period) -- see notes/control.md for the tolerance.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Any, Callable

import numpy as np
import numpy.typing as npt

from ntv_control.laws import Command, ControllerConfig, TiltController
from ntv_control.pi import TiltGains

Array = npt.NDArray[np.float64]


def default_config(law: str = 'steering', data_path: str | None = None,
                   **kw: Any) -> ControllerConfig:
    """Controller config with the vehicle numbers of ipm.yaml."""
    from ntv_sim.model import ipm
    m = ipm.load(data_path)
    lay = m.data['layout']
    eq = ipm.equilibrium(m, 0.0)
    return ControllerConfig(law=law, wheelbase_m=float(lay['wheelbase_m']),
                            gravity_mps2=float(m.gravity), com_height_m=float(eq.com[1]),
                            half_track_m=float(lay['track_w_m']) / 2,
                            tilt_limit_rad=float(m.data['tilt_limit_rad']), **kw)


def imu_row(fields: dict[str, Any]) -> Array:
    o, w, a = fields['orientation'], fields['angular_velocity'], fields['linear_acceleration']
    return np.array([o['x'], o['y'], o['z'], o['w'], w['x'], w['y'], w['z'],
                     a['x'], a['y'], a['z']], float)


class MessageFeeder:
    """Feeds (topic, t, fields) messages into a controller (and an estimator).

    ``drop(topic, t)`` may hide messages (the input-loss tests). Returns the command of
    a potentiometer sample, else None.
    """

    def __init__(self, ctrl: TiltController, estimator: Any | None = None,
                 drop: Callable[[str, float], bool] | None = None) -> None:
        self.ctrl = ctrl
        self.estimator = estimator
        self.drop = drop
        self._imu: dict[str, Array] = {}
        self._theta = 0.0

    def feed(self, topic: str, t: float, fields: dict[str, Any]) -> Command | None:
        if self.drop is not None and self.drop(topic, t):
            return None
        c = self.ctrl
        if topic == '/ntv/odom':
            c.on_odom(t, float(fields['twist']['twist']['linear']['x']))
        elif topic == '/ntv/steering':
            c.on_steering(t, float(fields['position'][0]))
        elif topic in ('/ntv/imu/chassis', '/ntv/imu/body'):
            self._imu[topic] = imu_row(fields)
            if self.estimator is not None and len(self._imu) == 2 and topic == '/ntv/imu/body':
                s = self.estimator.step(t, self._imu['/ntv/imu/chassis'],
                                        self._imu['/ntv/imu/body'], self._theta)
                c.on_ground_forces(t, float(s.acceleration[1]), float(s.acceleration[2]))
        elif topic == '/ntv/ground_forces':
            a = fields['acceleration']
            c.on_ground_forces(t, float(a['y']), float(a['z']))
        elif topic == '/ntv/tilt/potentiometer':
            self._theta = float(fields['position'][0])
            return c.on_potentiometer(t, self._theta)
        return None


@dataclass
class LoopRun:
    """Trajectory of one closed-loop run (one row per sensor sample)."""

    speed_mps: float
    law: str
    t: Array
    theta_d: Array             # true theta_d (truth topic)
    target: Array              # the loop's limited target
    theta_star: Array          # the law's target (before limits)
    torque_cmd: Array
    tilt_torque: Array         # torque at J_r,d on m_b1 (truth): minus the motor torque
    mode: Array
    p2: Array
    counts: dict[str, int] = field(default_factory=dict)
    wall_s: float = 0.0


def make_estimator() -> Any:
    from ntv_estimation.pipeline import EstimatorConfig, OnlineEstimator
    return OnlineEstimator(EstimatorConfig(method='kalman'))


def run_closed_loop(speed_mps: float, law: str = 'steering', gains: TiltGains | None = None,
                    duration_s: float | None = None, seed: int = 0, noise: bool = True,
                    drop: Callable[[str, float], bool] | None = None,
                    config: ControllerConfig | None = None,
                    delay_samples: int = 0) -> LoopRun:
    """The slalom at ``speed_mps`` with the tilt controller in the loop, in one process.

    ``delay_samples`` > 0 applies each command that many periods late (the DDS loop's
    worst case is one).
    """
    import time
    from ntv_sim.live import LiveRun
    from ntv_sim.run import RunRequest
    t0 = time.perf_counter()
    cfg = config or default_config(law)
    ctrl = TiltController(cfg, gains or TiltGains())
    feeder = MessageFeeder(ctrl, make_estimator() if law == 'zero_torque' else None, drop)
    live = LiveRun(RunRequest(speed_mps=speed_mps, tilt='controller', duration_s=duration_s,
                              seed=seed, noise=noise))
    cols: dict[str, list[float]] = {k: [] for k in ('t', 'theta_d', 'target', 'theta_star',
                                                    'torque_cmd', 'tilt_torque', 'mode', 'p2')}
    torque = 0.0
    pending = [0.0] * delay_samples
    last: Command | None = None
    while not live.done:
        if delay_samples:
            pending.append(torque)
            torque = pending.pop(0)
        msgs = live.step(torque)
        truth = None
        for topic, t, fields in msgs:
            cmd = feeder.feed(topic, t, fields)
            if cmd is not None:
                last = cmd
            if topic == '/ntv/sim/truth':
                truth = (t, fields)
        # a sample without a fresh command (potentiometer dropped): the sim_node
        # rule -- the last command until it goes stale -- is one period here
        torque = last.torque if (last is not None and truth is not None
                                 and abs(last.t_s - truth[0]) < 1e-9) else 0.0
        if truth is not None:
            t, f = truth
            cols['t'].append(t)
            cols['theta_d'].append(float(f['theta_d']))
            cols['tilt_torque'].append(float(f['tilt_torque']))
            c = last if last is not None else Command(t, 0, 0, 0, 0, law, 0, 0)
            cols['target'].append(c.theta_d_target)
            cols['theta_star'].append(c.theta_star)
            cols['torque_cmd'].append(c.torque)
            cols['mode'].append(c.mode)
            cols['p2'].append(c.p2_m)
    arr = {k: np.asarray(v, float) for k, v in cols.items()}
    return LoopRun(speed_mps, law, counts=dict(ctrl.counts),
                   wall_s=time.perf_counter() - t0, **arr)


def tracking_metrics(run: LoopRun, angle_limit_rad: float) -> dict[str, float]:
    """RMS / peak theta_d error against theta* (clipped at the angle limit) and against the
    loop's rate-limited target; peak |torque at J_r,d| (N m)."""
    star = np.clip(run.theta_star, -angle_limit_rad, angle_limit_rad)
    e_star = run.theta_d - star
    e_loop = run.theta_d - run.target
    return {'rms_error_theta_star_rad': float(np.sqrt(np.mean(e_star ** 2))),
            'peak_error_theta_star_rad': float(np.abs(e_star).max()),
            'rms_error_target_rad': float(np.sqrt(np.mean(e_loop ** 2))),
            'peak_error_target_rad': float(np.abs(e_loop).max()),
            'peak_abs_jrd_torque_nm': float(np.abs(run.tilt_torque).max()),
            'rms_jrd_torque_nm': float(np.sqrt(np.mean(run.tilt_torque ** 2))),
            'peak_abs_p2_m': float(np.abs(run.p2).max())}


def open_loop_metrics(speed_mps: float, tilt: str) -> dict[str, float]:
    """Peak and RMS torque at J_r,d on m_b1 of the ``driver`` / ``none`` runs (constraint)."""
    from ntv_sim import ipm_sim
    from ntv_sim.model import ipm
    m = ipm.load()
    mo = ipm_sim.simulate(m, ipm_sim.RunConfig(speed_mps, tilt,
                                               duration_s=float(m.data['course']['duration_s'])))
    tau = mo.tilt_torque
    return {'peak_abs_jrd_torque_nm': float(np.abs(tau).max()),
            'rms_jrd_torque_nm': float(np.sqrt(np.mean(tau ** 2))),
            'peak_abs_theta_d_rad': float(np.abs(mo.tilt_angle).max())}


def make_offline_controller(req: Any) -> Callable[[Any], float]:
    """For ``ntv sim --tilt controller``: a controller(sim) -> torque over the simulator.

    Each call measures the simulator's current sample with the run's own sensor errors
    (the same draw ``simulate_run`` then writes into the bag) and feeds the messages to
    the node's core, law ``steering``.
    """
    from ntv_sim.live import LiveRun
    ctrl = TiltController(default_config('steering'), TiltGains())
    feeder = MessageFeeder(ctrl)
    meter = LiveRun(req)           # its sensor-error draw and message builders only

    def controller(sim: Any) -> float:
        meter.k = sim.k
        cmd = None
        for topic, t, fields in meter._messages(sim.motion(start=sim.k), 0):
            out = feeder.feed(topic, t, fields)
            cmd = out if out is not None else cmd
        return cmd.torque if cmd is not None else 0.0
    return controller


def finite_or_nan(x: float) -> float:
    return x if math.isfinite(x) else float('nan')
