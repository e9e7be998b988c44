r"""The slalom course of seed 000 section V, Fig. 16, eqs. (14)-(16).

Two tangent arcs of radius R move the path sideways by d. With H1 = (0, 0) the centre
of the first arc and H2 = (a, b) that of the second, (14) gives a = 2R - d (15),
b = sqrt(4R^2 - a^2) (16) and the tangency point C1 = (R - d/2, b/2). Each arc turns the
heading by alpha = atan2(b/2, R - d/2) over a length R alpha; the course is

    lead-in straight | arc 1, kappa = +1/R (left) | arc 2, kappa = -1/R | lead-out

so the path ends parallel to where it started, d to the left (mirrored: to the right).
World frame REP 103: x along the lead-in, y to its left; kappa > 0 turns left.

The paper's tangent arcs make the curvature jump, which no driven vehicle can follow (the
steering angle would have to jump too). The arcs are therefore joined by clothoids of
length ``transition_m`` centred on the junctions: the curvature ramps linearly there, the
heading change of every arc is kept, and the course stays within millimetres of (14)-(16).

A vehicle does not follow even a clothoid's corners: its tires build their lateral force
over a relaxation length, so the curvature it drives is the course's smoothed in distance
(``relaxation_m``: the sd of a Gaussian; 0 keeps the clothoids exact). Without it the yaw
acceleration v^2 dkappa/ds steps at every corner, and an IMU ahead of its body's mass
centre reads the step (u_x r') as content above 8 Hz that no vehicle has.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
import math

import numpy as np
import numpy.typing as npt
from scipy.special import ndtr

Array = npt.NDArray[np.float64]
SMOOTH_REACH_SD = 9.0      # the smoothing's reach, in sd (Slalom.curvature)


@dataclass(frozen=True)
class Slalom:
    radius_m: float = 25.0
    offset_m: float = 4.0
    lead_in_m: float = 15.0
    mirror: bool = False
    transition_m: float = 2.0
    relaxation_m: float = 0.0

    def __post_init__(self) -> None:
        if not 0 <= self.relaxation_m < self.transition_m + 1.0:
            raise ValueError(f'course relaxation_m must be in [0, transition_m + 1 m), got '
                             f'{self.relaxation_m}')
        if not 0 <= self.transition_m < self.arc_length_m:
            raise ValueError(f'course transition_m must be in [0, arc length), got '
                             f'{self.transition_m}')
        if not self.radius_m > 0:
            raise ValueError(f'course radius_m must be > 0, got {self.radius_m}')
        if not 0 < self.offset_m < 2 * self.radius_m:
            raise ValueError(f'course offset_m must be in (0, 2 R), got {self.offset_m}')
        if not self.lead_in_m >= 0:
            raise ValueError(f'course lead_in_m must be >= 0, got {self.lead_in_m}')

    @property
    def a(self) -> float:
        return 2 * self.radius_m - self.offset_m                       # (15)

    @property
    def b(self) -> float:
        return float(np.sqrt(4 * self.radius_m ** 2 - self.a ** 2))    # (16)

    @property
    def arc_angle_rad(self) -> float:
        return float(np.arctan2(self.b / 2, self.radius_m - self.offset_m / 2))  # C1 of (14)

    @property
    def arc_length_m(self) -> float:
        return self.radius_m * self.arc_angle_rad

    @property
    def phase_edges_m(self) -> tuple[float, float, float]:
        """Distances where arc 1 starts, arc 2 starts, lead-out starts."""
        s1 = self.lead_in_m
        return s1, s1 + self.arc_length_m, s1 + 2 * self.arc_length_m

    def _knots(self) -> tuple[Array, Array]:
        s1, s2, s3 = self.phase_edges_m
        h = self.transition_m / 2
        k = 1.0 / self.radius_m
        return (np.array([s1 - h, s1 + h, s2 - h, s2 + h, s3 - h, s3 + h]),
                np.array([0.0, k, k, -k, -k, 0.0]))

    def curvature(self, s: Array) -> Array:
        """kappa(s), 1/m, + turning left: piecewise linear through the clothoids, smoothed
        by the Gaussian of sd ``relaxation_m`` (exactly: each corner of slope change c
        at x_i adds c E[(s - x_i - sd Z)+] = c (d Phi(d / sd) + sd phi(d / sd)),
        d = s - x_i; each jump J adds J Phi(d / sd))."""
        ss = np.asarray(s, float)
        sd = self.relaxation_m
        if self.transition_m == 0:
            s1, s2, s3 = self.phase_edges_m
            jumps = ((s1, 1.0), (s2, -2.0), (s3, 1.0))
            step = ((lambda d: ndtr(d / sd)) if sd > 0
                    else (lambda d: np.where(d >= 0, 1.0, 0.0)))
            k = sum((j * step(ss - x) for x, j in jumps), np.zeros_like(ss)) / self.radius_m
        elif sd == 0:
            k = np.interp(ss, *self._knots())
        else:
            # the same sum, split: c sd max(d, 0) summed over the corners is the unsmoothed
            # ramp (np.interp through the knots); the rest, c sd (d Phi + phi - max(d, 0)),
            # is below 1e-19 c sd beyond |d| = SMOOTH_REACH_SD, so it is evaluated only
            # near each corner (the driver's 0.1 ms grid is 2e5 points: 5x faster). On
            # sorted distances (every grid) "near" is looked for only in the span
            # searchsorted gives, twice the reach wide, and the ramp interpolated only
            # between the first and last knot (beyond them it is the knots' end value, 0,
            # as np.interp gives it): the same points, where 6 passes over the 2e5 took
            # 5 ms of a 20 s run's 12 ms driver, measured
            xs, ks = self._knots()
            slopes = np.concatenate([[0.0], np.diff(ks) / np.diff(xs), [0.0]])
            flat = ss.reshape(-1)
            ordered = bool(np.all(flat[1:] >= flat[:-1]))
            k = np.zeros(ss.shape)
            kf = k.reshape(-1)
            lo, hi = np.searchsorted(flat, xs[[0, -1]]) if ordered else (0, flat.size)
            kf[lo:hi] = np.interp(flat[lo:hi], xs, ks)
            reach = SMOOTH_REACH_SD * sd
            for x, c in zip(xs, np.diff(slopes)):
                lo, hi = (np.searchsorted(flat, [x - 2 * reach, x + 2 * reach]) if ordered
                          else (0, flat.size))
                span = kf[lo:hi]
                near = np.abs(flat[lo:hi] - x) < reach
                d = (flat[lo:hi][near] - x) / sd
                span[near] += c * sd * (d * ndtr(d) + np.exp(-0.5 * d * d) / np.sqrt(2 * np.pi)
                                        - np.maximum(d, 0.0))
        return -k if self.mirror else k

    def straight_beyond_m(self) -> tuple[float, float] | None:
        """(s_lo, s_hi): the curvature is exactly 0 at s < s_lo and s > s_hi (the knots'
        ramp and the smoothing's reach); None when it is nowhere exactly 0 (the smoothed
        jumps of transition_m 0)."""
        if self.transition_m == 0 and self.relaxation_m > 0:
            return None
        xs, _ = self._knots()
        reach = SMOOTH_REACH_SD * self.relaxation_m
        return float(xs[0] - reach), float(xs[-1] + reach)

    @cached_property
    def _track(self) -> tuple[Array, Array, Array, Array]:
        """Heading and position on a 1 cm grid over the curved part (trapezoid in s)."""
        s1, _, s3 = self.phase_edges_m
        margin = self.transition_m + 6 * self.relaxation_m     # the smoothing's tails
        start = s1 - margin
        grid = np.arange(start, s3 + margin + 0.01, 0.01)
        k = self.curvature(grid) * (-1.0 if self.mirror else 1.0)
        heading = np.concatenate([[0.0], np.cumsum(0.5 * (k[1:] + k[:-1]) * np.diff(grid))])
        c, sn = np.cos(heading), np.sin(heading)
        x = start + np.concatenate([[0.0], np.cumsum(0.5 * (c[1:] + c[:-1]) * np.diff(grid))])
        y = np.concatenate([[0.0], np.cumsum(0.5 * (sn[1:] + sn[:-1]) * np.diff(grid))])
        return grid, heading, x, y

    def pose(self, s: Array) -> tuple[Array, Array, Array]:
        """World x, y (m) and heading (rad) at distance s."""
        s = np.asarray(s, float)
        grid, heading, gx, gy = self._track
        sign = -1.0 if self.mirror else 1.0
        inside = np.clip(s, grid[0], grid[-1])
        h = np.interp(inside, grid, heading)
        x = np.interp(inside, grid, gx)
        y = np.interp(inside, grid, gy)
        # straight beyond the grid, along the end headings
        before = np.minimum(s - grid[0], 0.0)
        after = np.maximum(s - grid[-1], 0.0)
        x = x + before + after * np.cos(heading[-1])
        y = y + after * np.sin(heading[-1])
        return x, sign * y, sign * h

    def phase(self, s: Array) -> npt.NDArray[np.intp]:
        """Manoeuvre phase index: 0 lead-in, 1 first arc, 2 second arc, 3 lead-out."""
        return np.searchsorted(np.array(self.phase_edges_m), np.asarray(s, float), side='right')


@dataclass(frozen=True)
class SteadyTurn:
    """A lead-in straight, then a circle of constant curvature (steady-state cornering)."""

    radius_m: float = 25.0
    lead_in_m: float = 15.0
    mirror: bool = False

    def __post_init__(self) -> None:
        if not self.radius_m > 0:
            raise ValueError(f'turn radius_m must be > 0, got {self.radius_m}')

    @property
    def phase_edges_m(self) -> tuple[float, ...]:
        return (self.lead_in_m,)

    def curvature(self, s: Array) -> Array:
        k = np.where(np.asarray(s, float) >= self.lead_in_m, 1.0 / self.radius_m, 0.0)
        return -k if self.mirror else k

    def straight_beyond_m(self) -> tuple[float, float] | None:
        """(s_lo, s_hi): the curvature is exactly 0 at s < s_lo (and nowhere beyond)."""
        return self.lead_in_m, math.inf

    def pose(self, s: Array) -> tuple[Array, Array, Array]:
        s = np.asarray(s, float)
        u = np.maximum(s - self.lead_in_m, 0) / self.radius_m
        x = np.minimum(s, self.lead_in_m) + self.radius_m * np.sin(u)
        y = self.radius_m * (1 - np.cos(u))
        sign = -1.0 if self.mirror else 1.0
        return x, sign * y, sign * u

    def phase(self, s: Array) -> npt.NDArray[np.intp]:
        return np.searchsorted(np.array(self.phase_edges_m), np.asarray(s, float), side='right')
