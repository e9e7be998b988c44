"""The closed tilt loop in one process: simulator, (estimator,) controller, no DDS.

The simulator side is :class:`ntv_sim.live.LiveRun`, which yields exactly the messages
``sim_node`` publishes (same seed, same sensor errors); the controller side is the same
:class:`~.laws.TiltController` core the node runs, fed the same fields in the same
order; the ``zero_torque`` law gets its ground forces from the pairing core that
``estimator_node`` runs (:class:`ntv_estimation.estimator_core.EstimatorCore`).

Timing model, the one the lockstep DDS loop realises (``sim_node`` ``lockstep:=true``,
``tilt_controller_node`` ``input_sync_s`` > 0): the command of sample k is computed from
the potentiometer, steering, odometry (the latest at or before k) and ground forces of
sample k -- every other input of a sample is delivered before its potentiometer sample
-- and stamped with sample k's stamp; the simulator applies it over [k, k+1). Times are
taken from the header stamps (:func:`.input_sync.header_s`, as the node reads them), so a
stale input is judged on the same float. The estimator pairs both IMUs of sample k with
theta_d of sample k (it waits for the potentiometer of their stamp), as estimator_node
does. With that, this loop and the lockstep DDS loop compute the same numbers.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
import time
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from ntv_bag.stamps import header_ns
from ntv_control.input_sync import header_s
from ntv_control.laws import Command, ControllerConfig, TiltController
from ntv_control.pi import TiltGains

if TYPE_CHECKING:    # the estimator (filterpy and all) is imported for zero_torque only
    from ntv_estimation.estimator_core import EstimatorCore

Array = npt.NDArray[np.float64]


def default_config(law: str = 'steering', data_path: str | None = None,
                   **kw: Any) -> ControllerConfig:
    """Controller config with the vehicle numbers of ipm.yaml."""
    from ntv_sim import vehicle
    from ntv_sim.model import ipm
    m = vehicle.load(data_path).model
    lay = m.data['layout']
    eq = ipm.equilibrium(m, 0.0)
    return ControllerConfig(law=law, wheelbase_m=float(lay['wheelbase_m']),
                            gravity_mps2=float(m.gravity), com_height_m=float(eq.com[1]),
                            half_track_m=float(lay['track_w_m']) / 2,
                            tilt_limit_rad=float(m.data['tilt_limit_rad']), **kw)


class MessageFeeder:
    """Feeds (topic, t, fields) messages into a controller (and an estimator).

    ``drop(topic, t)`` may hide messages (the input-loss tests). Returns the command of
    a potentiometer sample, else None.
    """

    def __init__(self, ctrl: TiltController, estimator: EstimatorCore | None = None,
                 drop: Callable[[str, float], bool] | None = None) -> None:
        self.ctrl = ctrl
        self.estimator = estimator
        self.drop = drop

    def feed(self, topic: str, t: float, fields: dict[str, Any]) -> Command | None:
        if self.drop is not None and self.drop(topic, t):
            return None
        c = self.ctrl
        ts = header_s(fields) if 'header' in fields else t
        if topic == '/ntv/odom':
            c.on_odom(ts, float(fields['twist']['twist']['linear']['x']))
        elif topic == '/ntv/steering':
            c.on_steering(ts, float(fields['position'][0]))
        elif topic in ('/ntv/imu/chassis', '/ntv/imu/body'):
            if self.estimator is not None:
                from ntv_estimation.estimator_core import imu_row
                stream = 'chassis' if topic == '/ntv/imu/chassis' else 'body'
                for stamp, s in self.estimator.add_imu(stream, header_ns(fields),
                                                       imu_row(fields)):
                    c.on_ground_forces(stamp * 1e-9, float(s.acceleration[1]),
                                       float(s.acceleration[2]))
        elif topic == '/ntv/ground_forces':
            a = fields['acceleration']
            c.on_ground_forces(ts, float(a['y']), float(a['z']))
        elif topic == '/ntv/tilt/potentiometer':
            if self.estimator is not None:
                # the estimator answers the IMU samples of this stamp once theta_d is in
                for stamp, s in self.estimator.add_tilt(header_ns(fields), list(fields['name']),
                                                        list(fields['position'])):
                    c.on_ground_forces(stamp * 1e-9, float(s.acceleration[1]),
                                       float(s.acceleration[2]))
            return c.on_potentiometer(ts, float(fields['position'][0]))
        return None

    def feed_sample(self, msgs: list[tuple[str, float, dict[str, Any]]]) -> Command | None:
        """One sample's messages, the potentiometer last (the lockstep input rule)."""
        cmd = None
        pot = [m for m in msgs if m[0] == '/ntv/tilt/potentiometer']
        for topic, t, fields in [m for m in msgs if m[0] != '/ntv/tilt/potentiometer'] + pot:
            out = self.feed(topic, t, fields)
            cmd = out if out is not None else cmd
        return cmd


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


def make_estimator() -> EstimatorCore:
    """The pairing core of estimator_node with its default parameters."""
    from ntv_estimation.estimator_core import EstimatorCore, NodeParams
    return EstimatorCore(NodeParams())


def run_closed_loop(speed_mps: float, law: str = 'steering', gains: TiltGains | None = None,
                    duration_s: float | None = None, seed: int = 0, noise: bool = True,
                    drop: Callable[[str, float], bool] | None = None,
                    config: ControllerConfig | None = None,
                    delay_samples: int = 0) -> LoopRun:
    """The slalom at ``speed_mps`` with the tilt controller in the loop, in one process.

    ``delay_samples`` > 0 applies each command that many periods late (a latency study;
    the lockstep DDS loop has none beyond the one period by design).
    """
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
        truth = next(((t, f) for topic, t, f in msgs if topic == '/ntv/sim/truth'), None)
        cmd = feeder.feed_sample(msgs)
        if cmd is not None:
            last = cmd
        # a sample without its command (potentiometer dropped): zero torque, as sim_node
        # in lockstep after its wait times out
        torque = cmd.torque if cmd is not None else 0.0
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


def closed_loop_messages(req: Any, law: str = 'steering') -> tuple[list, Any]:
    """For ``ntv sim --tilt controller``: every message of the closed-loop run of ``req``.

    The same loop as :func:`run_closed_loop` (the node's core fed sample by sample, the
    run's own sensor errors); returns the messages in publishing order, exactly what
    sim_node would put on the graph, and the :class:`~ntv_sim.live.LiveRun`.
    """
    from ntv_sim.live import LiveRun
    ctrl = TiltController(default_config(law), TiltGains())
    feeder = MessageFeeder(ctrl, make_estimator() if law == 'zero_torque' else None)
    live = LiveRun(req)
    out: list = []
    torque = 0.0
    while not live.done:
        msgs = live.step(torque)
        out.extend(msgs)
        cmd = feeder.feed_sample(msgs)
        torque = cmd.torque if cmd is not None else 0.0
    return out, live

