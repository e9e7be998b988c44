"""The vehicle file (ntv_sim.vehicle) and the IMU mounting in the simulator's kinematics."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation
import yaml

from ntv_sim import ipm_sim, vehicle
from ntv_sim.sensors import models as sensors


def _full():
    return yaml.safe_load(vehicle.DEFAULT_FILE.read_text())


def test_base_and_overrides_equal_the_full_file():
    over = {'base': 'ipm',
            'bodies': [{'name': 'm_b2', 'mass_kg': 150.0}],
            'imus': [{'name': 'body', 'position_m': [0.3, 0.05, -0.1],
                      'orientation_xyzw': [0.0, 0.0, 0.0, 1.0]}],
            'sensors': {'potentiometer': {'offset_rad': 0.01, 'gain': 0.98}}}
    full = _full()
    full['bodies'][1]['mass_kg'] = 150.0
    full['imus'][1]['position_m'] = [0.3, 0.05, -0.1]
    full['sensors']['potentiometer'].update(offset_rad=0.01, gain=0.98)
    a, b = vehicle.from_data(over), vehicle.from_data(full)
    assert a.key == b.key
    assert a.model.mass[1] == 150.0 and a.model.mass[0] == vehicle.load().model.mass[0]
    assert a.potentiometer.theta_d(a.potentiometer.reading(np.array([0.2]))) == \
        pytest.approx(0.2, abs=1e-15)


@pytest.mark.parametrize('doc, message', [
    ({'base': 'ipm', 'sensors': {'imu': {'rate': 100}}}, 'unknown key sensors.imu.rate'),
    ({'base': 'ipm', 'imus': [{'name': 'body', 'position_m': 'x'}]},
     'imus[body].position_m: expected a list'),
    ({'base': 'ipm', 'bodies': [{'name': 'm_b9', 'mass_kg': 1.0}]}, "no entry named 'm_b9'"),
    ({'base': 'paper'}, 'base: expected one of ipm'),
    ({'base': 'ipm', 'imus': [{'name': 'body', 'orientation_xyzw': [0, 0, 0, 0.5]}]},
     'orientation_xyzw: expected a unit quaternion'),
    ({'base': 'ipm', 'sensors': {'potentiometer': {'gain': -1.0}}},
     'sensors.potentiometer.gain: must be > 0'),
    ({'base': 'ipm', 'sensors': {'odom': {'rate_hz': 0}}}, 'sensors.odom.rate_hz: must be > 0'),
])
def test_a_wrong_key_is_one_line_naming_it(doc, message):
    with pytest.raises(vehicle.VehicleFileError, match=message.replace('[', r'\[')) as e:
        vehicle.from_data(doc, 'my.yaml')
    assert str(e.value).startswith('my.yaml: ') and '\n' not in str(e.value)


@pytest.mark.parametrize('path', [('sensors', 'steering', 'rate_hz'), ('course', 'radius_m'),
                                  ('imus',)])
def test_a_full_file_needs_every_key(path):
    doc = _full()
    node = doc
    for k in path[:-1]:
        node = node[k]
    del node[path[-1]]
    with pytest.raises(vehicle.VehicleFileError, match=f"missing key {'.'.join(path)}"):
        vehicle.from_data(doc)


def test_the_paper_reading_is_the_default():
    # the body IMU 0.1605 m below m_b2's mass centre (ipm.yaml's assumed reading), both
    # axis-aligned, the potentiometer exact, every sensor at the contract's rates
    v = vehicle.load()
    assert v.model.imu('body').position_m.tolist() == [0.0, 0.0, -0.1605]
    assert v.model.imu('chassis').position_m.tolist() == [0.0, 0.0, 0.0]
    for name in ('chassis', 'body'):
        assert v.model.imu(name).orientation_xyzw.tolist() == [0.0, 0.0, 0.0, 1.0]
    assert (v.potentiometer.offset_rad, v.potentiometer.gain) == (0.0, 1.0)
    assert v.rate_hz == 100.0 and v.sensors['odom']['rate_hz'] == 50.0


def _motion(v, rate=1000.0):
    cfg = ipm_sim.RunConfig(8.0, 'driver', duration_s=6.0, sample_rate_hz=rate)
    return ipm_sim.simulate(v.model, cfg)


def test_mounting_moves_the_readings_as_a_rigid_body():
    # Two mountings on m_b2: their accelerations differ by d^2/dt^2 of R(t) (p_B - p_A),
    # R(t) the body's attitude; the second derivative is taken numerically from the
    # attitude at 1 kHz (roll from the model's coordinates, heading the integral of
    # v kappa: independent of the formula in ipm_sim.imu_motion) over the whole run after
    # the start (the driven curvature is smooth: course.py, relaxation_m). Rotated
    # mountings read R_m^T of the same vectors.
    doc = _full()
    doc['imus'][1]['position_m'] = [0.35, -0.08, 0.12]
    q_m = Rotation.from_euler('xyz', [0.05, -0.04, 0.08])
    doc['imus'][1]['orientation_xyzw'] = q_m.as_quat().tolist()
    base, moved = vehicle.load(), vehicle.from_data(doc)
    ma, mb = _motion(base), _motion(moved)
    a, b = ma.imus[1], mb.imus[1]
    dt = 1e-3
    kappa = ipm_sim.slalom_course(base.model).curvature(8.0 * ma.t)
    heading = ma.yaw[0] + np.concatenate([[0.0], np.cumsum(4.0 * (kappa[1:] + kappa[:-1]) * dt)])
    psi = ma.extra['q'][:, 5]
    attitude = Rotation.from_euler('xyz', np.column_stack([psi, 0 * psi, heading]))
    d = attitude.apply(np.array([0.35, -0.08, 0.12]) - np.array([0.0, 0.0, -0.1605]))
    dd = (d[2:] - 2 * d[1:-1] + d[:-2]) / dt ** 2
    got = (b.acceleration - a.acceleration)[1:-1]
    use = ma.t[1:-1] > 0.5
    scale = np.sqrt(np.mean(got[use] ** 2))
    assert scale > 0.05 and use.sum() > 5000
    assert np.sqrt(np.mean((got - dd)[use] ** 2)) < 2e-3 * scale
    # the sensor frame is the body's turned by the mounting
    r_a = Rotation.from_euler('xyz', a.orientation_rpy)
    r_b = Rotation.from_euler('xyz', b.orientation_rpy)
    assert ((r_a * q_m).inv() * r_b).magnitude().max() < 1e-9
    ia, ib = sensors.ideal_imu(a), sensors.ideal_imu(b)
    np.testing.assert_allclose(ib.angular_velocity, q_m.apply(ia.angular_velocity, inverse=True),
                               atol=1e-9)


def test_the_default_mounting_keeps_the_roll_plane_readings():
    # The paper's body IMU (0.1605 m below m_b2's centre, axis-aligned): its lateral and
    # vertical specific force are the roll-plane kinematics; what the full rigid-body
    # transfer adds (yaw rate and yaw acceleration times the lever) stays below 1 % of the
    # lateral acceleration's RMS (measured 0.0035 m/s^2 peak at 8 m/s).
    m = _motion(vehicle.load(), 100.0)
    imu = sensors.ideal_imu(m.imus[1])
    lat = imu.linear_acceleration[:, 1]
    zero = np.zeros_like(m.yaw)
    model = vehicle.load().model
    roll = ipm_sim.imu_motion(model, model.imu('body'), m.extra['q'], m.extra['qd'],
                              m.extra['qdd'], ipm_sim.PathSamples(m.speed, zero, zero, zero,
                                                                  m.yaw))
    planar = sensors.ideal_imu(roll).linear_acceleration[:, 1]
    assert np.max(np.abs(lat - planar)) < 0.01 * np.sqrt(np.mean(lat ** 2))
