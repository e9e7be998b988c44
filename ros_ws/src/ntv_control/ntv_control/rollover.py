r"""Quasi-static rollover thresholds of seed 000 Appendix A, (A1)-(A11).

The vehicle is split at the tilt joint J (J1): the tilting, "non-chassis" part m_b (m_b2
with m_b8, which rides on m_b2's strut J11) and the chassis part m_c (m_b1, the
six-link mechanism and the side wheels). From ipm.yaml (Table III, the equilibrium
geometry): h_b, h_c the heights of M_b, M_c above J; h_w the side-wheel centre height;
h_cw = h_w - (height of J) (J1 lies below the wheel centres, hence h_w - h_cw in the
paper's denominators); t half the track. a_l/g at which the inner side wheel lifts
(F_y1 = 0 in (A7)):

    (A8)  whole-car tilt  (theta_w = theta_b = theta: wheels and body lean together)
    (A9)  half-car tilt   (theta_w = 0, body leans theta_b = theta)
    (A10) nontilting      (theta_w = theta_b = 0)
    (A11) for 0 < theta < pi/2: (A8) > (A9) > (A10)

``theta`` is the lean into the turn; the thresholds are even in the sign of the lean
relative to the turn, so a negative theta_d (leaning left in a left turn) is taken by its
magnitude.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

from ntv_control.errors import ControlError

TILTING = ('m_b2', 'm_b8')


@dataclass(frozen=True)
class RolloverGeometry:
    """Appendix A quantities (m, kg)."""

    m_b: float
    m_c: float
    h_b: float
    h_c: float
    h_w: float
    h_cw: float
    t: float

    @property
    def e(self) -> float:            # (A2) m_b : m_c = e : f, e + f = 1
        return self.m_b / (self.m_b + self.m_c)

    @property
    def f(self) -> float:
        return self.m_c / (self.m_b + self.m_c)


def geometry_from_model(data_path: str | None = None) -> RolloverGeometry:
    from ntv_sim import vehicle
    m = vehicle.load(data_path).model
    bodies = {b['name']: b for b in m.data['bodies']}
    j1 = next(j for j in m.data['joints'] if j['name'] == 'J1')
    b1 = bodies[j1['bodies'][0]]
    y_j = float(b1['position'][1]) + float(j1['point_i'][1])
    mb = sum(float(bodies[n]['mass_kg']) for n in TILTING)
    yb = sum(float(bodies[n]['mass_kg']) * float(bodies[n]['position'][1]) for n in TILTING) / mb
    rest = [b for n, b in bodies.items() if n not in TILTING]
    mc = sum(float(b['mass_kg']) for b in rest)
    yc = sum(float(b['mass_kg']) * float(b['position'][1]) for b in rest) / mc
    tire = next(t for t in m.data['tires'] if t['name'] == 'W2')
    y_w = float(bodies[tire['body']]['position'][1])          # side-wheel centre
    t_half = float(m.data['layout']['track_w_m']) / 2
    return RolloverGeometry(m_b=mb, m_c=mc, h_b=yb - y_j, h_c=yc - y_j, h_w=y_w,
                            h_cw=y_w - y_j, t=t_half)


def whole_car_tilt(g: RolloverGeometry, theta_w: float, theta_b: float) -> float:
    """(A8) = x_m / y_m with (A3), (A4)."""
    xm = (g.e * (g.h_w * math.sin(theta_w) + g.t + g.h_b * math.sin(theta_b))
          + g.f * (g.h_w * math.sin(theta_w) + g.t))                        # (A3)
    ym = (g.e * ((g.h_w - g.h_cw) * math.cos(theta_w) + g.h_b * math.cos(theta_b))
          + g.f * ((g.h_w - g.h_cw) * math.cos(theta_w) + g.h_c))          # (A4)
    return xm / ym


def half_car_tilt(g: RolloverGeometry, theta_b: float) -> float:
    """(A9): theta_w = 0."""
    return ((g.e * (g.t + g.h_b * math.sin(theta_b)) + g.f * g.t)
            / (g.e * (g.h_w - g.h_cw + g.h_b * math.cos(theta_b))
               + g.f * (g.h_w - g.h_cw + g.h_c)))


def nontilting(g: RolloverGeometry) -> float:
    """(A10): theta_w = theta_b = 0."""
    return g.t / (g.e * (g.h_w - g.h_cw + g.h_b) + g.f * (g.h_w - g.h_cw + g.h_c))


def thresholds(theta_d_rad: float, geometry: RolloverGeometry | None = None
               ) -> dict[str, float]:
    """The contract's JSON keys (a_l/g) at a lean of |theta_d_rad|."""
    if not (math.isfinite(theta_d_rad) and abs(theta_d_rad) < math.pi / 2):
        raise ControlError(f'theta_d must be finite and |theta_d| < pi/2 rad, got {theta_d_rad}')
    g = geometry or geometry_from_model()
    th = abs(theta_d_rad)
    return {'whole_car_tilt': whole_car_tilt(g, th, th), 'half_car_tilt': half_car_tilt(g, th),
            'nontilting': nontilting(g)}
