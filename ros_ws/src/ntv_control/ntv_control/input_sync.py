"""How the controller reads the time of an input, and which inputs of a stamp are due.

Both the node and the offline loop (:mod:`.offline`) read stamps through
:func:`header_s`, so a stale input is judged on the same float in both. With
``input_sync_s`` > 0 the node answers the potentiometer sample of stamp t only once
:class:`InputSync` finds no other input of stamp t missing (steering; ground forces for
``zero_torque``; odometry when one is due at t: the first ever, and then on the grid of
the odometry stamps seen).
"""
from __future__ import annotations

from typing import Any

from ntv_bag.stamps import NS_PER_S, header_ns


def header_s(msg: Any) -> float:
    """A message's header stamp in s (a message, or its fields as a mapping).

    sec + nanosec * 1e-9, not header_ns * 1e-9: the two round differently in the last
    bit, and the controller has always read its stamps this way.
    """
    sec, nanosec = divmod(header_ns(msg), NS_PER_S)
    return sec + nanosec * 1e-9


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

    def missing(self, ns: int) -> list[str]:
        out = []
        if self.steering_ns < ns:
            out.append('steering')
        if self.need_forces and self.forces_ns < ns:
            out.append('ground_forces')
        if self.odom_due(ns):
            out.append('odom')
        return out
