"""The markers of the IPM (ntv_sim.scene): what a viewer draws is the model's geometry."""
import math

import numpy as np

from ntv_sim import scene, vehicle


def _points(tree, ns='bodies'):
    return {m['id']: np.array([[p['y'], p['z']] for p in m['points']])
            for m in tree['markers'] if m['ns'] == ns}


def test_the_vehicle_at_rest_is_drawn_mirror_symmetric():
    """Table III is symmetric about the vertical (m_b4/m_b6, m_b5/m_b7): so must be every
    drawn point set, in base_link y (left) and z (up)."""
    model = vehicle.load().model
    tree = scene.markers(model, model.q0, 0.0)
    assert len(tree['markers']) == model.n_bodies + len(model.tire_names) + 1
    pts = np.vstack(list(_points(tree).values()))
    mirrored = pts * [-1.0, 1.0]
    d = max(np.min(np.linalg.norm(pts - p, axis=1)) for p in mirrored)
    assert d < 1e-9, d
    wheels = [m for m in tree['markers'] if m['ns'] == 'tires']
    ys = sorted(m['pose']['position']['y'] for m in wheels)
    assert math.isclose(ys[0], -ys[2], abs_tol=1e-9) and abs(ys[1]) < 1e-9


def test_a_rolled_body_is_drawn_rolled_about_plus_x():
    """Roll phi of the chassis turns its outline by phi about its mass centre,
    counter-clockwise in (y, z): a rotation about +x takes +y towards +z, so the left side
    goes up and the vehicle leans right (positive roll, CONTRACT.md)."""
    model = vehicle.load().model
    q = model.q0.copy()
    phi = 0.2
    q[2] = phi                                          # m_b1's paper angle
    rest, rolled = _points(scene.markers(model, model.q0, 0.0))[0], \
        _points(scene.markers(model, q, 0.0))[0]
    c = np.array([0.0, model.q0[1]])                   # its mass centre in (y, z)
    rot = np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])
    assert np.allclose((rest - c) @ rot.T + c, rolled, atol=1e-12)
    left = rest[:, 0] > 0.1
    assert np.all(rolled[left, 1] > rest[left, 1])      # the left side went up
