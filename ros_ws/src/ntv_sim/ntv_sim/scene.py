"""The IPM as a viewer draws it: a ``visualization_msgs/MarkerArray`` from the roll-plane
coordinates of one sample (plain Python: the message as nested dicts, as
:mod:`ntv_sim.topics` gives every topic).

Frame ``base_link`` (REP 103: x forward, y left, z up), the roll plane being its y-z
plane: paper (x, y) = REP 103 (y, z), and a body's paper angle phi is its roll about +x
(positive leaning right, CONTRACT.md)::

            m_b2 (driver, frame)          one LINE_STRIP per body through the points
               |  J1, J_r,d               where its joints and springs attach (the
     m_b6 ---- m_b3 ---- m_b4             six-link mechanism), closed round its mass
      |        m_b1        |              centre; a CYLINDER per wheel (axle along y,
     m_b7     m_b8       m_b5             diameter to the road, from the tire's rim point
     (W3)     (W1)       (W2)             and section height); a CUBE for the road.
   =================================== road
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from ntv_sim.topics import IMU_TOPICS, stamp

Array = npt.NDArray[np.float64]
CUBE, CYLINDER, LINE_STRIP = 1, 3, 4         # visualization_msgs/Marker types
WHEEL_WIDTH_M = 0.08                         # drawn only (the roll-plane model has none)
COLOURS = {'chassis': (0.20, 0.40, 0.80), 'body': (0.85, 0.45, 0.10),
           'link': (0.30, 0.30, 0.30), 'wheel': (0.10, 0.10, 0.10),
           'road': (0.55, 0.55, 0.50)}


def body_points(model: Any) -> list[Array]:
    """Per body, the attachment points of its joints, springs and tire in its own frame
    (paper x, y, m), ordered round its mass centre, which is included."""
    out = []
    for b in range(model.n_bodies):
        pts = [np.zeros(2)]
        pts += [s for s, bi in zip(model.row_si, model.row_bi) if bi == b]
        pts += [s for s, bj in zip(model.row_sj, model.row_bj) if bj == b]
        pts += [s for s, (bi, _) in zip(model.sp_si, model.sp_b) if bi == b]
        pts += [s for s, (_, bj) in zip(model.sp_sj, model.sp_b) if bj == b]
        uniq: list[Array] = []
        for p in pts:
            if all(np.linalg.norm(p - u) > 1e-6 for u in uniq):
                uniq.append(np.asarray(p, dtype=float))
        arr = np.array(uniq)
        centre = arr.mean(axis=0)
        order = np.argsort(np.arctan2(arr[:, 1] - centre[1], arr[:, 0] - centre[0]))
        out.append(arr[order])
    return out


def _roll_quat(phi: float) -> dict[str, float]:
    return {'x': math.sin(phi / 2), 'y': 0.0, 'z': 0.0, 'w': math.cos(phi / 2)}


def _to_base(q: Array, b: int, p: Array) -> tuple[float, float]:
    """A point of body b (paper frame, body-fixed) in base_link's (y, z). base_link
    follows the chassis (m_b1) sideways: the roll-plane model's lateral coordinate is
    the course's, the path itself goes to odom -> base_link."""
    x, y, phi = q[3 * b] - q[0], q[3 * b + 1], q[3 * b + 2]
    c, s = math.cos(phi), math.sin(phi)
    return float(x + c * p[0] - s * p[1]), float(y + s * p[0] + c * p[1])


def _kind(name: str) -> str:
    return {'m_b1': 'chassis', 'm_b2': 'body'}.get(name, 'link')


def markers(model: Any, q: Array, t_s: float, frame_id: str = 'base_link',
            outlines: list[Array] | None = None) -> dict[str, Any]:
    """The MarkerArray of sample ``q`` (24 roll-plane coordinates, paper frame) at
    ``t_s``; ``outlines``: :func:`body_points` of the model (computed once)."""
    outlines = body_points(model) if outlines is None else outlines
    header = {'stamp': stamp(t_s), 'frame_id': frame_id}
    out: list[dict[str, Any]] = []

    def marker(ns: str, mid: int, kind: int, colour: str, **fields: Any) -> dict[str, Any]:
        r, g, b = COLOURS[colour]
        m = {'header': header, 'ns': ns, 'id': mid, 'type': kind, 'action': 0,
             'frame_locked': False, 'color': {'r': r, 'g': g, 'b': b, 'a': 1.0},
             'pose': {'position': {'x': 0.0, 'y': 0.0, 'z': 0.0},
                      'orientation': {'x': 0.0, 'y': 0.0, 'z': 0.0, 'w': 1.0}},
             'scale': {'x': 0.02, 'y': 0.0, 'z': 0.0}}
        m.update(fields)
        return m
    for b, name in enumerate(model.body_names):
        pts = [_to_base(q, b, p) for p in outlines[b]]
        pts.append(pts[0])                     # closed round the body
        out.append(marker('bodies', b, LINE_STRIP, _kind(name),
                          points=[{'x': 0.0, 'y': y, 'z': z} for y, z in pts]))
    road_z = math.inf
    for k, tire in enumerate(model.tire_names):
        b = int(model.tr_b[k])
        rim_y, rim_z = _to_base(q, b, model.tr_s[k])
        cy, cz = _to_base(q, b, np.zeros(2))   # the wheel turns about its body's centre
        radius = math.hypot(rim_y - cy, rim_z - cz) + float(model.tr_len[k])
        road_z = min(road_z, cz - radius)
        phi = float(q[3 * b + 2])
        # CYLINDER axis is its z: turned onto y (the axle), then rolled with the body
        qa = (math.sin(-math.pi / 4), 0.0, 0.0, math.cos(-math.pi / 4))
        qr = (math.sin(phi / 2), 0.0, 0.0, math.cos(phi / 2))
        x = qr[0] * qa[3] + qr[3] * qa[0]
        w = qr[3] * qa[3] - qr[0] * qa[0]
        out.append(marker('tires', k, CYLINDER, 'wheel',
                          pose={'position': {'x': 0.0, 'y': cy, 'z': cz},
                                'orientation': {'x': x, 'y': 0.0, 'z': 0.0, 'w': w}},
                          scale={'x': 2 * radius, 'y': 2 * radius, 'z': WHEEL_WIDTH_M},
                          text=tire))
    out.append(marker('road', 0, CUBE, 'road',
                      pose={'position': {'x': 0.0, 'y': 0.0, 'z': road_z - 0.005},
                            'orientation': {'x': 0.0, 'y': 0.0, 'z': 0.0, 'w': 1.0}},
                      scale={'x': 3.0, 'y': 1.6, 'z': 0.01}))
    return {'markers': out}


def body_roll_quat(q: Array, b: int) -> dict[str, float]:
    """Orientation of body b in base_link (its roll about +x)."""
    return _roll_quat(float(q[3 * b + 2]))


Transform = tuple[str, str, tuple[float, float, float], tuple[float, float, float, float]]


def transforms(model: Any, q: Array, x_m: float, y_m: float, yaw_rad: float
               ) -> list[Transform]:
    """The moving frames of one sample: odom -> base_link (the course position and
    heading), base_link -> each body (its mass centre and roll); (parent, child,
    translation m, rotation xyzw)."""
    out: list[Transform] = [('odom', 'base_link', (float(x_m), float(y_m), 0.0),
                             (0.0, 0.0, math.sin(yaw_rad / 2), math.cos(yaw_rad / 2)))]
    for b, name in enumerate(model.body_names):
        y, z = _to_base(q, b, np.zeros(2))
        r = _roll_quat(float(q[3 * b + 2]))
        out.append(('base_link', name, (0.0, y, z), (r['x'], r['y'], r['z'], r['w'])))
    return out


def static_transforms(model: Any) -> list[Transform]:
    """The fixed frames: each IMU on its body (the vehicle file's mounting), and the
    road, which is odom's ground."""
    out: list[Transform] = [('odom', 'road', (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))]
    for imu in model.imus:
        p = tuple(float(v) for v in imu.position_m)
        o = tuple(float(v) for v in imu.orientation_xyzw)
        frame = IMU_TOPICS[imu.name][1] if imu.name in IMU_TOPICS else f'imu_{imu.name}'
        out.append((imu.body, frame, p, o))               # type: ignore[arg-type]
    return out
