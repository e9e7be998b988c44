"""How the controller node takes its messages: stamps, joints, which inputs are due.

Both the node and the offline loop (:mod:`.offline`) read stamps through
:func:`header_s`, so a stale input is judged on the same float in both. With
``input_sync_s`` > 0 the node answers the potentiometer sample of stamp t only once
:class:`InputSync` finds no other input of stamp t missing (steering; ground forces for
``zero_torque``; odometry when one is due at t: the first ever, and then on the grid of
the odometry stamps seen).

:class:`ControllerInputs` is the node's message handling without rclpy: each message (or
a mapping of its fields) with the node's clock; an invalid stamp, one the stream's
:class:`~ntv_bag.input_guard.StampGate` refuses, or a JointState without its joint is
rejected and counted; the values go to the :class:`~.laws.TiltController` core, which
bounds them by their physical envelopes.
"""
from __future__ import annotations

from collections import Counter
from typing import Any

from ntv_bag.input_guard import InputParams, StampGate, admit_message, get_field
from ntv_bag.stamps import NS_PER_S, header_ns
from ntv_control.laws import Command, TiltController

TOPICS = {'potentiometer': '/ntv/tilt/potentiometer', 'steering': '/ntv/steering',
          'odom': '/ntv/odom', 'ground_forces': '/ntv/ground_forces'}
JOINTS = {'potentiometer': 'tilt_joint', 'steering': 'steering_joint'}


def ns_s(ns: int) -> float:
    """A stamp in ns as the controller reads it, s.

    sec + nanosec * 1e-9, not ns * 1e-9: the two round differently in the last bit, and
    the controller has always read its stamps this way.
    """
    sec, nanosec = divmod(ns, NS_PER_S)
    return sec + nanosec * 1e-9


def header_s(msg: Any) -> float:
    """A message's header stamp in s (a message, or its fields as a mapping)."""
    return ns_s(header_ns(msg))


class InputSync:
    """Which inputs of stamp t are still due (stamps in ns)."""

    GRID_TOL_NS = 1000

    def __init__(self, law: str) -> None:
        self.need_forces = law == 'zero_torque'
        self.steering_ns = -1
        self.forces_ns = -1
        self.odom_ns: list[int] = []           # the last two odometry stamps
        self.odom_period_ns: int | None = None

    def on_odom(self, ns: int) -> None:
        if self.odom_ns and ns > self.odom_ns[-1]:
            d = ns - self.odom_ns[-1]
            # the smallest spacing seen is the period (a gap only widens one)
            self.odom_period_ns = d if self.odom_period_ns is None else min(
                self.odom_period_ns, d)
        self.odom_ns = (self.odom_ns + [ns])[-2:]

    def odom_due(self, ns: int) -> bool:
        if not self.odom_ns:
            return True                        # the first ever: wait for it
        last = self.odom_ns[-1]
        if last >= ns:
            return False
        if self.odom_period_ns is None:
            return True                        # period not known yet: wait for the next
        r = (ns - last) % self.odom_period_ns
        return min(r, self.odom_period_ns - r) <= self.GRID_TOL_NS

    def forget(self, name: str) -> None:
        """Drop the stamps kept of input ``name`` (its source's clock moved)."""
        if name == 'steering':
            self.steering_ns = -1
        elif name == 'ground_forces':
            self.forces_ns = -1
        elif name == 'odom':
            self.odom_ns, self.odom_period_ns = [], None

    def missing(self, ns: int) -> list[str]:
        out = []
        if self.steering_ns < ns:
            out.append('steering')
        if self.need_forces and self.forces_ns < ns:
            out.append('ground_forces')
        if self.odom_due(ns):
            out.append('odom')
        return out


class ControllerInputs:
    """The controller node's inputs without rclpy: checked, then handed to ``core``.

    ``on_<input>(msg, now_ns)`` takes one message (or a mapping of its fields) received
    at ``now_ns`` on the node's clock. The potentiometer is not answered here:
    :meth:`potentiometer` returns its stamp and theta_d (or None, rejected), and the node
    answers it (:meth:`answer`) when the input sync allows.
    """

    def __init__(self, core: TiltController, sync: InputSync, params: InputParams) -> None:
        self.core = core
        self.sync = sync
        self._tolerance_s = params.stamp_tolerance_s
        self._gates = {name: StampGate(params.stamp_tolerance_s) for name in TOPICS}
        self._last_ns = dict.fromkeys(TOPICS, -1)
        self.rejected: Counter[str] = Counter()
        self.received = 0
        self.restarts = 0
        self.time_jumps: list[str] = []     # one line per jump back (the node logs them)

    def rejected_total(self) -> int:
        return sum(self.rejected.values()) + sum(self.core.rejected.values())

    def _stamp(self, name: str, msg: Any, now_ns: int) -> int | None:
        self.received += 1
        stamp, reset, refused = admit_message(self._gates[name], name, msg, now_ns,
                                              self.rejected)
        if refused:
            stamp = None
        elif reset:
            self.restarts += 1
            self.core.forget(name)
            self.sync.forget(name)
        elif stamp is not None and self._last_ns[name] - stamp > NS_PER_S * self._tolerance_s:
            # The node's clock went back with the stamps (a looped replay with --clock, a
            # restarted simulator on sim time): start again, integrator and inputs, or the
            # potentiometer would be "not increasing" until time passes the old stamps.
            self.time_jumps.append(
                f'time jumped back {(self._last_ns[name] - stamp) / NS_PER_S:.3f} s on '
                f'{TOPICS[name]} (to {stamp / NS_PER_S:.3f} s): controller state reset')
            self.restarts += 1
            self.core.restart()
            for other in TOPICS:
                self.sync.forget(other)
                self._last_ns[other] = -1
            self._gates = {n: StampGate(self._tolerance_s) for n in TOPICS}
            self._gates[name].admit(stamp, now_ns)
        if stamp is not None:
            self._last_ns[name] = max(self._last_ns[name], stamp)
        return stamp

    def _joint(self, name: str, msg: Any) -> float | None:
        """The position of the input's joint, named in the message, else None (counted)."""
        try:
            names, positions = list(get_field(msg, 'name')), list(get_field(msg, 'position'))
        except (TypeError, KeyError, AttributeError):
            names, positions = [], []
        joint = JOINTS[name]
        if joint in names and len(positions) == len(names):
            return positions[names.index(joint)]
        self.rejected[f'{name}_joint_missing'] += 1
        return None

    def on_odom(self, msg: Any, now_ns: int) -> None:
        stamp = self._stamp('odom', msg, now_ns)
        if stamp is not None:
            self.core.on_odom(ns_s(stamp), _number(msg, 'twist.twist.linear.x'))
            self.sync.on_odom(stamp)

    def on_steering(self, msg: Any, now_ns: int) -> None:
        stamp = self._stamp('steering', msg, now_ns)
        delta = None if stamp is None else self._joint('steering', msg)
        if stamp is not None and delta is not None:
            self.core.on_steering(ns_s(stamp), delta)
            self.sync.steering_ns = max(self.sync.steering_ns, stamp)

    def on_forces(self, msg: Any, now_ns: int) -> None:
        stamp = self._stamp('ground_forces', msg, now_ns)
        if stamp is not None:
            self.core.on_ground_forces(ns_s(stamp), _number(msg, 'acceleration.y'),
                                       _number(msg, 'acceleration.z'))
            self.sync.forces_ns = max(self.sync.forces_ns, stamp)

    def potentiometer(self, msg: Any, now_ns: int) -> tuple[int, float] | None:
        """(stamp ns, theta_d) of a potentiometer message to answer, or None."""
        stamp = self._stamp('potentiometer', msg, now_ns)
        theta = None if stamp is None else self._joint('potentiometer', msg)
        return None if stamp is None or theta is None else (stamp, theta)

    def answer(self, stamp_ns: int, theta: float) -> Command | None:
        """The command of an accepted potentiometer sample (None: the core rejects it)."""
        return self.core.on_potentiometer(ns_s(stamp_ns), theta)


def _number(msg: Any, path: str) -> float:
    """A numeric field as a float (NaN when it is none: the core rejects it)."""
    try:
        return float(get_field(msg, path))
    except (TypeError, ValueError, KeyError, AttributeError, OverflowError):
        return float('nan')
