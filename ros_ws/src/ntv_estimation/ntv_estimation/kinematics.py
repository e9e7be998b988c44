r"""Six-link kinematics of seed 000 section IV, (6)-(13), from the simulator's geometry.

::

         M_b (non-chassis mass centre)
           \  l_b, theta_b            paper frame: x to the LEFT, y up
            \                         angles + counter-clockwise (leaning right)
     M_c o   \
        l_ch  \
              o J1 (on the chassis m_b1, height h_o above the road)
              |
       -------+------- road, O2 below

The mechanism has one degree of freedom (section IV), so theta_b, phi, theta_sl and
theta_sr are functions of theta_d, (6)-(9). The paper gives no formula for them; their
only source here is the simulator's own model of the vehicle file (default
``ntv_sim/data/ipm.yaml``, :mod:`ntv_sim.vehicle`): the roll-plane model is driven quasi-statically
through theta_d in [-0.5, 0.5] rad at zero speed (a slow sine, 80 s per period, so that
velocities are ~1e-2 rad/s and the damper forces negligible), the up- and down-going
branches are averaged (the damper lag has opposite signs on them) and tabulated on a
fine grid. Every quantity is then an interpolation in that table: one source of truth
for the geometry, the masses and the static spring sag.

Two readings of the mass-centre position are offered:

* ``paper``: (10)-(11) with the two-mass approximation, M_b at the fixed distance l_b
  from J1 along the tilting body and M_c at l_ch along the chassis. Sign reading: the
  OCR'd (10) has ``+ M_c l_ch sin(phi)``; with phi measured in the same sense as
  theta_b (the simulator's psi) the chassis term must have the same sign as the body
  term, so both carry ``-sin``. l_b and l_ch are the t = 0 distances of the two mass
  centres from J1 (Tables III-IV).
* ``exact``: the mass centre of all eight bodies relative to J1 in the tabulated static
  configuration (what (10)-(11) approximate).

theta_m (12) and l_mo (13) follow from either; theta_m uses atan2, so L_cj,y = 0 is not
a division by zero.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from ntv_estimation.errors import ConfigError

if TYPE_CHECKING:
    from ntv_sim.model.ipm import IpmModel

Array = npt.NDArray[np.float64]

THETA_TABLE_LIMIT_RAD = 0.5     # table range; the tilt limiters stop at 0.35 rad
_GRID_N = 201


@dataclass(frozen=True)
class Kinematics:
    """Kinematic quantities at each sample (arrays of one shape), paper frame, SI."""

    theta_d: Array
    theta_b: Array        # (6) roll of m_b2 (tilting body) from the road normal
    phi: Array            # (7) roll of the chassis m_b1
    theta_sl: Array       # (8) camber of the left side wheel (m_b7)
    theta_sr: Array       # (9) camber of the right side wheel (m_b5)
    l_cj_x: Array         # (10) M from J1, x (left)
    l_cj_y: Array         # (11) M from J1, y (up)
    theta_m: Array        # (12)
    l_mo: Array           # (13)
    h_j1: Array           # height of J1 above the road
    x_j1: Array           # J1 lateral, from the midpoint of the side tire contacts
    x_front: Array        # W1 contact, lateral from that midpoint
    x_left: Array         # W3 contact
    x_right: Array        # W2 contact


@dataclass(frozen=True)
class SixLinkTable:
    """The tabulated static configuration of the roll-plane model versus theta_d."""

    grid: Array                       # theta_d, rad, increasing
    columns: dict[str, Array]         # name -> values on the grid
    total_mass_kg: float
    chassis_mass_kg: float
    l_b_m: float                      # t = 0: non-chassis mass centre to J1
    l_ch_m: float                     # t = 0: chassis mass centre to J1
    max_branch_gap_rad: float         # largest up/down branch difference of phi (quality)

    def evaluate(self, theta_d: Array | float, mass_centre: str = 'paper') -> Kinematics:
        """(6)-(13) at theta_d (clipped to the table), ``mass_centre`` 'paper' | 'exact'."""
        if mass_centre not in ('paper', 'exact'):
            raise ConfigError(f"mass_centre must be 'paper' or 'exact', got {mass_centre!r}")
        th = np.clip(np.asarray(theta_d, dtype=float), self.grid[0], self.grid[-1])

        def col(name: str) -> Array:
            return np.interp(th, self.grid, self.columns[name])

        theta_b, phi = col('theta_b'), col('phi')
        if mass_centre == 'paper':
            m, mc = self.total_mass_kg, self.chassis_mass_kg
            mb = m - mc
            # (10), (11): both angles in the simulator's sense (see module docstring)
            lx = (-mb * self.l_b_m * np.sin(theta_b) - mc * self.l_ch_m * np.sin(phi)) / m
            ly = (mb * self.l_b_m * np.cos(theta_b) + mc * self.l_ch_m * np.cos(phi)) / m
        else:
            lx, ly = col('l_cj_x'), col('l_cj_y')
        theta_m = -np.arctan2(lx, ly)                     # (12)
        l_mo = np.hypot(lx, ly)                           # (13)
        return Kinematics(th, theta_b, phi, col('theta_sl'), col('theta_sr'), lx, ly,
                          theta_m, l_mo, col('h_j1'), col('x_j1'), col('x_front'),
                          col('x_left'), col('x_right'))


def configuration_columns(m: IpmModel, q: Array) -> dict[str, Array]:
    """The table's columns from simulator configurations q (N, 3n), paper frame."""
    from ntv_sim.model import ipm as ipm_model  # the simulator's model: one source of data

    qb = np.asarray(q).reshape(len(q), m.n_bodies, 3)
    b1, b2 = m.tilt_bodies
    j1 = next(j for j in m.data['joints'] if j['name'] == 'J1')
    s1 = np.asarray(j1['point_i'], float)

    def point(body: int, s: Array) -> tuple[Array, Array]:
        c, sn = np.cos(qb[:, body, 2]), np.sin(qb[:, body, 2])
        return (qb[:, body, 0] + c * s[0] - sn * s[1], qb[:, body, 1] + sn * s[0] + c * s[1])

    jx, jy = point(b1, s1)
    com = ipm_model.mass_centre(m, np.asarray(q))
    tire_x = {}
    for w, name in enumerate(m.tire_names):
        tire_x[name] = point(int(m.tr_b[w]), m.tr_s[w])[0]
    mid = 0.5 * (tire_x['W2'] + tire_x['W3'])
    return {
        'theta_b': qb[:, b2, 2], 'phi': qb[:, b1, 2],
        'theta_sl': qb[:, m.body('m_b7'), 2], 'theta_sr': qb[:, m.body('m_b5'), 2],
        'l_cj_x': com[:, 0] - jx, 'l_cj_y': com[:, 1] - jy,
        'h_j1': jy, 'x_j1': jx - mid, 'x_front': tire_x['W1'] - mid,
        'x_left': tire_x['W3'] - mid, 'x_right': tire_x['W2'] - mid,
        'x_com': com[:, 0] - mid, 'y_com': com[:, 1],
    }


def build_table(model: IpmModel, period_s: float = 80.0) -> SixLinkTable:
    """Drive the simulator's model slowly through theta_d and tabulate (6)-(13)."""
    from ntv_sim.ipm_sim import RunConfig, make_simulator

    amp = THETA_TABLE_LIMIT_RAD * 1.02
    cfg = RunConfig(0.0, 'driver', duration_s=period_s)
    tt = cfg.t_half
    w = 2 * np.pi / period_s
    # theta_d, theta_d', theta_d'' of the quasi-static drive (replaces the driver model)
    theta = np.column_stack([amp * np.sin(w * tt), amp * w * np.cos(w * tt),
                             -amp * w * w * np.sin(w * tt)])
    motion = make_simulator(model, cfg, inputs={'theta': theta}).run()
    q = np.asarray(motion.extra['q'])
    th = motion.tilt_angle
    cols = configuration_columns(model, q)
    for j, name in enumerate(model.tire_names):
        cols[f'normal_{name}'] = motion.tire_normal_force[:, j]   # static tire loads
    grid = np.linspace(-THETA_TABLE_LIMIT_RAD, THETA_TABLE_LIMIT_RAD, _GRID_N)
    t = motion.t
    quarter = period_s / 4
    # branches: rising theta_d (t < T/4 and t > 3T/4) and falling (T/4 .. 3T/4)
    rising = (t <= quarter) | (t >= 3 * quarter)
    falling = ~rising
    out: dict[str, Array] = {}
    gap = 0.0
    for name, values in cols.items():
        branch = []
        for sel in (rising, falling):
            order = np.argsort(th[sel])
            branch.append(np.interp(grid, th[sel][order], values[sel][order]))
        out[name] = 0.5 * (branch[0] + branch[1])
        if name == 'phi':
            gap = float(np.max(np.abs(branch[0] - branch[1])))
    mass = model.mass
    b1 = int(model.tilt_bodies[0])
    q0 = model.q0.reshape(-1, 3)
    j1 = next(j for j in model.data['joints'] if j['name'] == 'J1')
    j1_pos = q0[b1, :2] + np.asarray(j1['point_i'], float)
    others = np.arange(model.n_bodies) != b1
    mb_pos = (mass[others, None] * q0[others, :2]).sum(0) / mass[others].sum()
    return SixLinkTable(grid=grid, columns=out, total_mass_kg=float(mass.sum()),
                        chassis_mass_kg=float(mass[b1]),
                        l_b_m=float(np.hypot(*(mb_pos - j1_pos))),
                        l_ch_m=float(np.hypot(*(q0[b1, :2] - j1_pos))),
                        max_branch_gap_rad=gap)


_TABLES: dict[bytes, SixLinkTable] = {}


def table_for(model: IpmModel) -> SixLinkTable:
    """The table of a vehicle's model, built once per process and model."""
    from ntv_sim.model import ipm as ipm_model

    key = ipm_model.model_key(model)
    if key not in _TABLES:
        _TABLES[key] = build_table(model)
    return _TABLES[key]
