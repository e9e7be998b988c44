r"""The IPM roll-plane model as pure MJCF: MuJoCo's baseline in ``ntv bench`` (only there).

The same eight bodies (Table III masses and inertias), joints (Table I/IV), suspensions
(Tables V, VII) and tires (Tables VI, VIII) as :mod:`ntv_sim.model.ipm`, written the way
a MuJoCo user would: a kinematic tree in joint coordinates with the loops closed by
equality constraints, so MuJoCo does what it is built for. The roll plane is MJCF's x-z
plane (paper x -> x, paper y -> z), hinges about -y so a positive angle is the paper's::

    m_b1 (slide x, slide z, hinge: the floating chassis)
      +- m_b2   hinge J1, driven to theta_d by a stiff position servo (J_r,d)
      |    +- m_b8   slide J11 along m_b2's axis
      |    +- m_b3   slide + hinge J4 (the point of m_b3 on m_b2's axis)
      +- m_b4   hinge J2     +- m_b5  planar (3 joints), J7 and J8 as tendon lengths
      +- m_b6   hinge J3     +- m_b7  planar (3 joints), J9 and J10 as tendon lengths
    J5, J6: connect equalities m_b3-m_b4, m_b3-m_b6 (loop closures)
    S1-S3: spatial tendons with stiffness, damping and free length
    W1-W3: frictionless sphere contacts (radius l_o at the rim point) on the floor plane,
           solref = (-K_t, -C_t): stiffness and damping given directly

Where it differs from ours (a timing baseline, not a second model to trust): MuJoCo's
constraints are soft (solref/solimp), the tilt is a servo rather than a rheonomic
constraint, and the path's lateral force acts on the chassis' slide-x coordinate (the
whole tree) instead of being shared among the tires by their normal forces. The inputs
(theta_d and the lateral force of the 20 s slalom at 8 m/s) go in as a control sequence
to ``mujoco.rollout``, so the 20 s run is one call into MuJoCo's C code.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from ntv_sim.model import ipm

SERVO_KP_NMPRAD = 2.0e5       # the tilt servo: stiff against ~1e3 N m/rad of gravity about J1
SERVO_KV_NMSPRAD = 2.0e3      # and near critically damped for the ~10 kg m^2 about J1


def _v(p: Any) -> str:
    """A paper-frame point [x, y] as an MJCF position 'x 0 z'."""
    return f'{float(p[0]):.9g} 0 {float(p[1]):.9g}'


def ipm_mjcf(model: ipm.IpmModel, dt_s: float = 1e-3, integrator: str = 'implicitfast') -> str:
    """MJCF of the IPM roll-plane model (module docstring)."""
    d = model.data
    names = list(model.body_names)
    pos = {n: model.q0[3 * k:3 * k + 2] for k, n in enumerate(names)}
    joints = {j['name']: j for j in d['joints']}
    parent = {'m_b2': ('m_b1', 'J1'), 'm_b4': ('m_b1', 'J2'), 'm_b6': ('m_b1', 'J3'),
              'm_b8': ('m_b2', 'J11'), 'm_b3': ('m_b2', 'J4'),
              'm_b5': ('m_b4', None), 'm_b7': ('m_b6', None)}
    children: dict[str, list[str]] = {n: [] for n in names}
    for child, (par, _) in parent.items():
        children[par].append(child)
    tires = {t['body']: t for t in d['tires']}
    tendon_sites: dict[str, list[tuple[str, Any]]] = {n: [] for n in names}   # tendon ends
    lengths: list[tuple[str, float]] = []
    for name in ('J7', 'J8', 'J9', 'J10'):
        j = joints[name]
        bi, bj = j['bodies']
        tendon_sites[bi].append((f'{name}_i', j['point_i']))
        tendon_sites[bj].append((f'{name}_j', j['point_j']))
        gap = (pos[bj] + np.asarray(j['point_j'])) - (pos[bi] + np.asarray(j['point_i']))
        lengths.append((name, float(np.hypot(*gap))))
    for s in d['suspensions']:
        bi, bj = s['bodies']
        tendon_sites[bi].append((f'{s["name"]}_i', s['point_i']))
        tendon_sites[bj].append((f'{s["name"]}_j', s['point_j']))

    def body(n: str) -> str:
        k = names.index(n)
        if n == 'm_b1':
            rel = pos[n]
            js = ('<joint name="x" type="slide" axis="1 0 0"/>'
                  '<joint name="z" type="slide" axis="0 0 1"/>'
                  '<joint name="psi" type="hinge" axis="0 -1 0"/>')
        else:
            par, jn = parent[n]
            rel = pos[n] - pos[par]
            if jn is None:                       # the wheel carriers: planar, closed by J7-J10
                js = (f'<joint name="{n}_x" type="slide" axis="1 0 0"/>'
                      f'<joint name="{n}_z" type="slide" axis="0 0 1"/>'
                      f'<joint name="{n}_psi" type="hinge" axis="0 -1 0"/>')
            elif joints[jn]['type'] == 'revolute':
                js = (f'<joint name="{jn}" type="hinge" axis="0 -1 0" '
                      f'pos="{_v(joints[jn]["point_j"])}"/>')
            elif joints[jn]['type'] == 'translational':
                js = f'<joint name="{jn}" type="slide" axis="0 0 1"/>'
            else:                                # revolute_translational: slide + hinge
                js = (f'<joint name="{jn}_s" type="slide" axis="0 0 1"/>'
                      f'<joint name="{jn}_r" type="hinge" axis="0 -1 0" '
                      f'pos="{_v(joints[jn]["point_j"])}"/>')
        i = float(model.inertia[k])
        out = (f'<body name="{n}" pos="{_v(rel)}">{js}'
               f'<inertial pos="0 0 0" mass="{float(model.mass[k]):.9g}" '
               f'diaginertia="{i:.9g} {i:.9g} {i:.9g}"/>')
        for sname, p in tendon_sites[n]:
            out += f'<site name="{sname}" pos="{_v(p)}"/>'
        if n in tires:
            t = tires[n]
            out += (f'<geom name="{t["name"]}" type="sphere" size="{t["section_height_m"]}" '
                    f'pos="{_v(t["point"])}" contype="1" conaffinity="0" condim="1" '
                    f'solref="{-t["stiffness_npm"]} {-t["damping_nspm"]}" mass="0"/>')
        for c in children[n]:
            out += body(c)
        return out + '</body>'

    tendons = ''
    for name, _ in lengths:
        tendons += (f'<spatial name="{name}"><site site="{name}_i"/>'
                    f'<site site="{name}_j"/></spatial>')
    for s in d['suspensions']:
        tendons += (f'<spatial name="{s["name"]}" stiffness="{s["stiffness_npm"]}" '
                    f'damping="{s["damping_nspm"]}" springlength="{s["length_m"]}">'
                    f'<site site="{s["name"]}_i"/><site site="{s["name"]}_j"/></spatial>')
    equality = ''
    for name in ('J5', 'J6'):
        j = joints[name]
        equality += (f'<connect body1="{j["bodies"][0]}" body2="{j["bodies"][1]}" '
                     f'anchor="{_v(j["point_i"])}"/>')
    for name, length in lengths:
        equality += f'<tendon tendon1="{name}" polycoef="{length:.9g} 0 0 0 0"/>'
    return (f'<mujoco model="ipm_roll_plane">'
            f'<option timestep="{dt_s}" integrator="{integrator}" '
            f'gravity="0 0 -{model.gravity}"/>'
            f'<worldbody><geom name="floor" type="plane" size="5 5 0.1" contype="0" '
            f'conaffinity="1"/>{body("m_b1")}</worldbody>'
            f'<tendon>{tendons}</tendon><equality>{equality}</equality>'
            f'<actuator><position name="tilt" joint="J1" kp="{SERVO_KP_NMPRAD}" '
            f'kv="{SERVO_KV_NMSPRAD}"/>'
            f'<motor name="lateral" joint="x" gear="1"/></actuator></mujoco>')
