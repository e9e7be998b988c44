# IPM diamond narrow tilting vehicle: the vehicle file of the paper's IPM vehicle, the
# default of every verb and node that takes one (--vehicle FILE, node parameter
# vehicle_file). Planar roll-plane multibody model of seed 000 (Chiou & Chen, IEEE/ASME
# Trans. Mechatronics 13(6), 2008), Fig. 7, Tables I, III-VIII; the sensors of its section
# VI and where they sit.
#
# A vehicle file of your own: either a full file with every key below, or
#   base: ipm                       # these tables...
#   imus:                           # ...and only what differs (lists of named entries
#     - {name: body, position_m: [0.12, 0.0, -0.05]}   # are merged by name)
#   sensors: {potentiometer: {offset_rad: 0.012, gain: 0.98}}
# A key that is not in this file, or a value of the wrong kind, is a one-line error
# naming the key (ntv_sim/vehicle.py). Keys `reading`, `what`, `source`, `note` are
# comments and are allowed anywhere.
#
# Frames and units (SI, radians):
# - the multibody data (bodies ... layout) are in the paper's roll-plane frame: x lateral
#   (to the vehicle's LEFT: Table III puts the right link m_b4 at x < 0), y vertical (up),
#   origin on the ground below the vehicle's centre plane. Angles psi about the
#   longitudinal axis, counter-clockwise from x to y, which is a lean to the right
#   (CONTRACT.md: paper (x, y, z) = REP 103 (y, z, x)). "The initial orientation angles of
#   body-fixed coordinates with respect to global coordinates were set at zero"
#   (section VI), so the body-fixed offsets of Tables IV, VII and VIII are also global
#   offsets at t = 0;
# - the IMU mountings (imus) are in REP 103 terms, as one measures them on the vehicle:
#   the body frame has x forward, y left, z up, its origin at the body's mass centre
#   (Table III), and turns with the body (roll about x).
#
# Every number below is copied from the table named in its `source`; interpretations of
# the OCR'd text are written beside the entry (`reading:`).

gravity_mps2: 9.81            # source: standard gravity (the paper does not print g)

bodies:                       # source: Table III (mass centre at t = 0, mass, inertia)
  - {name: m_b1, position: [0.0, 0.3799], mass_kg: 73.7, inertia_kgm2: 8.4096,
     what: "chassis (body 7 of Fig. 6)"}
  - {name: m_b2, position: [0.0, 0.7908], mass_kg: 141.3, inertia_kgm2: 9.3075,
     what: "front fork + driver and frame + rear-wheel connection (bodies 2, 3, 10)"}
  - {name: m_b3, position: [0.0, 0.3808], mass_kg: 2.55, inertia_kgm2: 0.1356,
     what: "upper link of the six-link mechanism (body 6)"}
  - {name: m_b4, position: [-0.3478, 0.2009], mass_kg: 6.34, inertia_kgm2: 0.0400,
     what: "right link of the six-link mechanism (body 8)"}
  - {name: m_b5, position: [-0.4385, 0.2205], mass_kg: 8.64, inertia_kgm2: 0.1052,
     what: "right wheel and assembler (body 9)"}
  - {name: m_b6, position: [0.3478, 0.2009], mass_kg: 6.34, inertia_kgm2: 0.0400,
     what: "left link of the six-link mechanism (body 5)"}
  - {name: m_b7, position: [0.4385, 0.2205], mass_kg: 8.64, inertia_kgm2: 0.1052,
     what: "left wheel and assembler (body 4)"}
  - {name: m_b8, position: [0.0, 0.1990], mass_kg: 22.2, inertia_kgm2: 0.1498,
     what: "front wheel + castor rear wheel (bodies 1, 11), acting together in the roll plane"}

# Joints: type and bodies from Table I, points (body-fixed, from each mass centre) from
# Table IV. Types: revolute (2 equations), translational (2), revolute_translational (1),
# revolute_revolute (1: a massless link of fixed length between the two points; the
# length is the distance of the points at t = 0, which the paper does not print).
joints:
  - {name: J1, type: revolute, bodies: [m_b1, m_b2], point_i: [0.0, -0.2152], point_j: [0.0, -0.6261]}
  - {name: J2, type: revolute, bodies: [m_b1, m_b4], point_i: [-0.4234, -0.2152], point_j: [-0.0756, -0.0362]}
  - {name: J3, type: revolute, bodies: [m_b1, m_b6], point_i: [0.4234, -0.2152], point_j: [0.0756, -0.0362]}
  - name: J4
    type: revolute_translational
    bodies: [m_b2, m_b3]
    point_i: [0.0, -0.4256]
    point_j: [0.0, -0.0156]
    axis_i: [0.0, 1.0]
    reading: >-
      Table I gives r-t with 1 equation but not the sliding axis. Read as a slider on the
      centre line of m_b2 (its body-fixed eta axis): the point of m_b3 stays on the axis
      of the tilting body and m_b3 rotates freely about it. With it the mechanism
      m_b1-m_b4-m_b3-m_b6 + m_b2 has one degree of freedom, as section IV states.
  - {name: J5, type: revolute, bodies: [m_b3, m_b4], point_i: [-0.3900, 0.0229], point_j: [-0.0422, 0.2028]}
  - {name: J6, type: revolute, bodies: [m_b3, m_b6], point_i: [0.3900, 0.0229], point_j: [0.0422, 0.2028]}
  - {name: J7, type: revolute_revolute, bodies: [m_b4, m_b5], point_i: [0.0074, -0.0337], point_j: [0.0414, -0.0728]}
  - {name: J8, type: revolute_revolute, bodies: [m_b4, m_b5], point_i: [0.0074, 0.1708], point_j: [0.0414, 0.1317]}
  - {name: J9, type: revolute_revolute, bodies: [m_b6, m_b7], point_i: [-0.0074, -0.0337], point_j: [-0.0414, -0.0728]}
  - {name: J10, type: revolute_revolute, bodies: [m_b6, m_b7], point_i: [-0.0074, 0.1708], point_j: [-0.0414, 0.1317]}
  - name: J11
    type: translational
    bodies: [m_b2, m_b8]
    point_i: [0.0, -0.5918]
    point_j: [0.0, 0.0]
    axis_i: [0.0, 1.0]
    reading: >-
      Table I: translational, 2 equations. Sliding axis read as the eta axis of m_b2 (the
      front fork / rear-wheel strut works vertically); relative rotation fixed at its
      t = 0 value (zero).

# Relative revolute driving constraint J_r,d (Appendix B): psi_m_b2 - psi_m_b1 = theta_d(t).
# theta_d > 0 tilts m_b2 to the right relative to the chassis.
tilt_joint: {name: J_rd, bodies: [m_b1, m_b2], revolute: J1}

# Point-to-point spring-dampers: Table V (original length, k, c), Table VII (bodies, points).
suspensions:
  - {name: S1, bodies: [m_b2, m_b8], point_i: [0.0, 0.0], point_j: [0.0, 0.0],
     length_m: 0.606, stiffness_npm: 3.5012e+4, damping_nspm: 2.694e+3,
     what: "front and rear suspension"}
  - {name: S2, bodies: [m_b4, m_b5], point_i: [-0.0074, 0.1837], point_j: [0.0414, -0.0728],
     length_m: 0.254, stiffness_npm: 3.7300e+4, damping_nspm: 4.499e+3,
     what: "right side suspension"}
  - {name: S3, bodies: [m_b6, m_b7], point_i: [0.0074, 0.1837], point_j: [-0.0414, -0.0728],
     length_m: 0.254, stiffness_npm: 3.7300e+4, damping_nspm: 4.499e+3,
     what: "left side suspension"}

# Tires, Appendix D (D1)-(D7): Table VI (section height l_o, K_t, C_t), Table VIII (point P
# on the rim, from the rim's mass centre). Unilateral: no force when the spring force is
# <= 0; the damper force is dropped when it would pull the tire down (D3).
tires:
  - {name: W1, body: m_b8, point: [0.0, -0.1313], section_height_m: 0.079,
     stiffness_npm: 1.76560e+5, damping_nspm: 9.78e+2, what: "front and rear tires together"}
  - {name: W2, body: m_b5, point: [-0.0365, -0.1285], section_height_m: 0.102,
     stiffness_npm: 1.11730e+5, damping_nspm: 6.30e+2, what: "right side tire"}
  - {name: W3, body: m_b7, point: [0.0365, -0.1285], section_height_m: 0.102,
     stiffness_npm: 1.11730e+5, damping_nspm: 6.30e+2, what: "left side tire"}

# The IMUs (section VI): two MicroStrain 3DM-GX1, one at the mass centre of m_b1 and one
# "at the approximated mass center of the other bodies", carried by m_b2 (CONTRACT.md:
# /ntv/imu/chassis and /ntv/imu/body). Each entry: the body it is fixed to; position_m,
# the sensor's origin in that body's frame (REP 103: x forward, y left, z up, from the
# body's mass centre, m): the roll-plane offsets (y, z) and the longitudinal offset x,
# which the yaw rate and yaw acceleration act on; orientation_xyzw, the sensor frame
# relative to the body frame (quaternion x, y, z, w: a vector v in the sensor frame is
# R(q) v in the body frame). A real IMU is never exactly axis-aligned: give its mounting.
imus:
  - {name: chassis, body: m_b1, position_m: [0.0, 0.0, 0.0],
     orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
     reading: "section VI: at the mass centre of m_b1; axis-aligned (the paper gives no mounting)"}
  - name: body
    body: m_b2
    position_m: [0.0, 0.0, -0.1605]
    orientation_xyzw: [0.0, 0.0, 0.0, 1.0]
    reading: >-
      assumed: "the approximated mass center of the other bodies" read as the mass centre
      of bodies m_b2..m_b8 at t = 0, y = 0.6300 m (Table III); the IMU sits on m_b2's
      centre line at about that height, 0.1605 m below m_b2's mass centre (0.7908 m; the
      number is kept from an earlier rounding, 0.3 mm above the computed centre);
      axis-aligned. The paper prints no position: this is an assumption.

# Slalom course, section V, (14)-(16): two tangent arcs of radius R, lateral offset d.
course:
  radius_m: 25.0              # source: section V, "R = 25 m"
  offset_m: 4.0               # source: section V, "d = 4 m"
  transition_m: 2.0           # assumed: clothoids of 2 m join the tangent arcs (curvature cannot jump; at 8 m/s the steering turns at ~0.15 rad/s through them)
  lead_in_m: 15.0             # assumed: straight before the first arc, long enough for the 3 Hz filter to settle (> 1.9 s at 8 m/s)
  relaxation_m: 0.45          # assumed: the path's curvature is the course's smoothed by a Gaussian of this sd in distance, the tires' lateral relaxation length (0.3-0.6 m for scooter tires); a vehicle cannot follow the clothoids' corners (course.py)
  speeds_mps: [4.7, 5.5, 6.9, 8.0]   # source: section VI
  duration_s: 20.0            # assumed: lead-in, both arcs (<= 4.3 s at 4.7 m/s), and a lead-out in which the roll settles

# Driver tilt model for --tilt driver (assumed: the paper gives no driver data). The driver
# leans m_b2 toward the lean that balances the path's lateral acceleration,
# theta* = -atan(v^2 kappa / g) (kappa > 0 turning left, so theta* < 0 leans left),
# limited by the tilt limiters, and follows it through a critically damped second-order lag.
driver:
  lag_natural_frequency_radps: 6.0   # assumed: a person tilting a 141 kg body reaches 90 % in about 0.65 s
  lag_damping_ratio: 1.0             # assumed: no overshoot in a deliberate lean
  preview_s: 0.3                     # assumed: drivers start leaning before the curve (look-ahead)

# Tilt limiters (section II-A says they exist; their angle is not printed).
tilt_limit_rad: 0.35          # assumed: 20 deg, beyond the balance lean on the course at 8 m/s (0.255 rad)

# Plan-view layout (Fig. 2 and Fig. 27 are missing from the text). The roll-plane model
# does not need these; the ground-force solver (Appendix F) and the steering output do.
layout:
  wheelbase_m: 0.90           # assumed: front wheel to the side-wheel axle, the axle the vehicle turns about (kinematic steer angle atan(L kappa)); 2 x 0.45 m, a scooter front end ahead of a 0.95 m track
  l_a_m: 0.70                 # assumed (ntv_estimation): P_A (front wheel) to O (mass centre projection); l_a + l_ob = wheelbase_m (the front wheel to the side-wheel axle)
  l_ob_m: 0.20                # assumed (ntv_estimation): O to P_B (cross intersection, side-wheel axle); the driver's seat 0.2 m ahead of the side axle
  l_c_m: 0.571                # derived (ntv_estimation): P_B to P_C (castor rear wheel), chosen so that the Appendix F spring cross with l_a, l_ob above and the Table V/VI springs carries, at rest and theta_d = 0, the same front+rear share of m g as the roll model's W1 (1054.9 N of 2645.9 N, ntv equilibrium); the two models then agree on the one load split they share (notes/estimation.md)
  track_w_m: 0.95             # derived: P_D to P_E = 2 x 0.475 m, the side tire contact points of Table VIII at t = 0 (0.4385 + 0.0365)
  h_o_m: 0.1647               # derived: the cross lies at the height of J1 (Appendix F); J1 at t = 0 from Tables III/IV (0.3799 - 0.2152)
  psi_f_rad: 0.44             # assumed: front suspension (fork) rake, 25 deg, typical of scooter forks
  psi_r_rad: 0.0              # assumed: rear castor suspension vertical

# The sensors' rates and error models (seed 000 section VI: two MicroStrain 3DM-GX1 and a
# potentiometer on theta_d). 3DM-GX1 numbers: MicroStrain 3DM-GX1 product data sheet
# (orientation, accelerometer and gyro specifications); the sheet's "noise" entries are
# read as white-noise densities. Where the sheet gives no number the entry says "assumed".
# The simulator samples the IMUs, the potentiometer and the steering on one clock (their
# rates must then be equal); the estimator node designs its filters for the IMU rate.
sensors:
  imu:                                # both IMUs
    rate_hz: 100.0                    # CONTRACT.md (the 3DM-GX1 can give up to 350 Hz)
    accel_range_mps2: 49.03           # data sheet: +/-5 g
    accel_bias_mps2: 0.0981           # data sheet: accelerometer bias stability +/-0.010 g (1 sigma, per axis, constant per run)
    accel_noise_density_mps2_rthz: 0.0039  # data sheet: 0.4 mg/sqrt(Hz)
    accel_bits: 16                    # data sheet: 16-bit A/D over the range
    gyro_range_radps: 5.236           # data sheet: +/-300 deg/s
    gyro_bias_radps: 0.01222          # data sheet: gyro bias stability +/-0.7 deg/s
    gyro_noise_density_radps_rthz: 0.00061  # data sheet: 0.035 deg/s/sqrt(Hz)
    gyro_bits: 16
    orientation_accuracy_rad: 0.00873 # data sheet: +/-0.5 deg static accuracy, modelled as a slow error (Gauss-Markov)
    orientation_error_tau_s: 5.0      # assumed: correlation time of the orientation error (the drift-correction time constant of the sensor's own filter)
    orientation_resolution_rad: 0.001745  # data sheet: 0.1 deg
    orientation_noise_rad: 0.0        # assumed: no white orientation noise beyond the resolution (the sheet states none); a recording's own level: ntv_ingest.noise
  potentiometer:
    rate_hz: 100.0                    # CONTRACT.md
    offset_rad: 0.0                   # calibration: reading = offset_rad + gain * theta_d (assumed exact for the paper's vehicle)
    gain: 1.0
    noise_rad: 0.00087                # assumed: 0.05 deg rms, a conductive-plastic pot read by a 12-bit ADC
    resolution_rad: 0.000384          # assumed: 12-bit ADC over 90 deg of travel
  steering:
    rate_hz: 100.0                    # CONTRACT.md
    noise_rad: 0.00087                # assumed: as the tilt potentiometer
    resolution_rad: 0.000384
  odom:
    rate_hz: 50.0                     # CONTRACT.md
    speed_noise_mps: 0.0              # assumed: the simulated odometry is exact (white noise per sample); a recording's own level: ntv_ingest.noise
    yaw_rate_noise_radps: 0.0         # assumed: as the speed
