r"""The slalom course of seed 000 section V, Fig. 16, eqs. (14)-(16).

Two tangent arcs of radius R move the path sideways by d. With H1 = (0, 0) the centre
of the first arc and H2 = (a, b) that of the second, (14) gives a = 2R - d (15),
b = sqrt(4R^2 - a^2) (16) and the tangency point C1 = (R - d/2, b/2). Each arc turns the
heading by alpha = atan2(b/2, R - d/2) over a length R alpha; the course is

    lead-in straight | arc 1, kappa = +1/R (left) | arc 2, kappa = -1/R | lead-out

so the path ends parallel to where it started, d to the left (mirrored: to the right).
World frame REP 103: x along the lead-in, y to its left; kappa > 0 turns left.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Slalom:
    radius_m: float = 25.0
    offset_m: float = 4.0
    lead_in_m: float = 15.0
    mirror: bool = False

    def __post_init__(self) -> None:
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

    def curvature(self, s: Array) -> Array:
        """kappa(s), 1/m, + turning left."""
        s = np.asarray(s, float)
        s1, s2, s3 = self.phase_edges_m
        k = np.where((s >= s1) & (s < s2), 1.0, 0.0) - np.where((s >= s2) & (s < s3), 1.0, 0.0)
        return (-k if self.mirror else k) / self.radius_m

    def pose(self, s: Array) -> tuple[Array, Array, Array]:
        """World x, y (m) and heading (rad) at distance s, in closed form."""
        s = np.asarray(s, float)
        r, alpha = self.radius_m, self.arc_angle_rad
        s1, s2, s3 = self.phase_edges_m
        sign = -1.0 if self.mirror else 1.0
        u1 = np.clip(s - s1, 0, s2 - s1) / r              # angle turned on arc 1
        u2 = np.clip(s - s2, 0, s3 - s2) / r              # angle turned back on arc 2
        heading = u1 - u2
        # arc 1 from the origin of its start, arc 2 from C1, straight parts along heading
        x = np.minimum(s, s1) + r * np.sin(u1) + r * (np.sin(alpha) - np.sin(alpha - u2))
        y = r * (1 - np.cos(u1)) + r * (np.cos(alpha - u2) - np.cos(alpha))
        tail = np.maximum(s - s3, 0)
        x = x + tail
        return x, sign * y, sign * heading

    def phase(self, s: Array) -> Array:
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

    def pose(self, s: Array) -> tuple[Array, Array, Array]:
        s = np.asarray(s, float)
        u = np.maximum(s - self.lead_in_m, 0) / self.radius_m
        x = np.minimum(s, self.lead_in_m) + self.radius_m * np.sin(u)
        y = self.radius_m * (1 - np.cos(u))
        sign = -1.0 if self.mirror else 1.0
        return x, sign * y, sign * u

    def phase(self, s: Array) -> Array:
        return np.searchsorted(np.array(self.phase_edges_m), np.asarray(s, float), side='right')
