# Flue (seed 002, Vieira, Nicolazzi, Roqueiro): parameters of the 6-DOF model (9)-(17).
# Fig. 5 (main dimensions) and the suspension report (Vieira 2009) are not available;
# what the seed states is marked 'seed 002', the rest is assumed with its reason.
model: flue
parameters:
  total_mass_kg: {value: 415.0, provenance: 'seed 002 §4 item 2: 415 kg including one passenger'}
  rear_mass_fraction: {value: 0.6, provenance: 'seed 002 §4 item 5: 60 % of the mass over the rear axle'}
  wheelbase_m: {value: 2.2038, provenance: 'reading of seed 002 §4: the analytical rolls 0.6304 rad (15 m/s) and 0.0809 rad (5 m/s) are atan(v^2 tan(delta)/(g L)) with delta = 0.07 rad (§5) for L = 2.2037 and 2.2038 m (g = 9.81); Fig. 5 missing'}
  front_half_track_m: {value: 0.45, provenance: 'assumed: b, front track 0.9 m of a narrow two-seat (tandem) vehicle, CLEVER-like 1 m width'}
  rear_wheel_mass_kg: {value: 12.0, provenance: 'assumed: RW (mass 1), driven rear wheel with hub'}
  front_wheel_mass_kg: {value: 10.0, provenance: 'assumed: RFW, LFW (masses 3, 4)'}
  wheel_radius_m: {value: 0.28, provenance: 'assumed: 15-inch-class tire; also the height h1, h3, h4 of the wheel masses and of the pitch centre'}
  chassis_cog_height_m: {value: 0.55, provenance: 'assumed: h2 of (3), main chassis (mass 2) with passenger'}
  chassis_ixx_kgm2: {value: 60.0, provenance: 'assumed: roll inertia of mass 2 about its COG, radius of gyration 0.40 m'}
  chassis_iyy_kgm2: {value: 190.0, provenance: 'assumed: pitch inertia, radius of gyration 0.70 m over a 3 m long body'}
  chassis_izz_kgm2: {value: 175.0, provenance: 'assumed: yaw inertia, radius of gyration 0.68 m'}
  suspension_stiffness_total_n_per_m: {value: 34000.0, provenance: 'assumed: k1 + k3 + k4 giving a 1.5 Hz heave frequency of the sprung mass (seed values in the unavailable report Vieira 2009); split in proportion to the static loads'}
  suspension_damping_total_ns_per_m: {value: 2200.0, provenance: 'assumed: c_z1 + c_z3 + c_z4, heave damping ratio 0.3; split like the springs'}
  gravity_mps2: {value: 9.81, provenance: 'standard gravity (the value with which the seed analytical rolls give one wheelbase)'}
  max_engine_torque_nm: {value: 73.0, provenance: 'seed 002 §4 item 10: maximum torque 73 N m, read as torque at the driven rear wheel (§3: torque supplied to wheels)'}
  max_speed_mps: {value: 15.0, provenance: 'seed 002 §4 item 3: longitudinal speed limited to 15 m/s'}
  rolling_resistance: {value: 0.012, provenance: 'assumed: passenger-car tire on asphalt'}
  drag_area_m2: {value: 0.45, provenance: 'assumed: Cd A of a narrow streamlined body (Cd 0.35, A 1.3 m^2)'}
  air_density_kgpm3: {value: 1.2, provenance: 'standard air'}
  governor_gain_nms: {value: 2000.0, provenance: 'assumed: speed governor gain (N m per m/s) enforcing the 15 m/s limit and holding the set speed while leaning (tried 300: speed rose 0.1 m/s in the lean-in); the seed names no speed controller'}
  roll_kp_nm_per_rad: {value: 48240.0, provenance: 'assumed: roll PID (seed 002 §4-5: STC/PID, unspecified); Kp = I_roll w^2 + m g h with I_roll about 180 kg m^2, w = 16 rad/s, m g h about 2160 N m. Chosen from w in {6, 8, 12, 16}: the max roll is the balance lean plus the tracking overshoot, which is below 1 % only from w = 16 (w = 6: 6 %); see notes/trike_flue.md'}
  roll_ki_nm_per_rads: {value: 48240.0, provenance: 'assumed: integral time 1 s (Ki = Kp / 1 s), removes the steady error between the multibody balance lean and the atan reference'}
  roll_kd_nms_per_rad: {value: 5184.0, provenance: 'assumed: Kd = 2 zeta w I_roll with zeta = 0.9, w = 16 rad/s'}
  steer_amplitude_rad: {value: 0.07, provenance: 'seed 002 §5: 0.07 rad steering (Fig. 6 missing)'}
  steer_edge_s: {value: 0.25, provenance: 'assumed: tanh edge time of the left-centre-right profile (Fig. 6 missing), 10-90 % rise in 0.55 s'}
  steer_times_s: {value: [1.5, 5.0, 7.5, 11.0], provenance: 'assumed: Fig. 6 shape: left from 1.5 s to 5 s, centre, right from 7.5 s to 11 s'}
  steer_duration_s: {value: 13.0, provenance: 'assumed: the profile plus 2 s'}
  accel_steer_edge_s: {value: 0.5, provenance: 'assumed: slower edges for the 45 s combined run (Fig. 11)'}
  accel_steer_times_s: {value: [5.0, 17.0, 23.0, 35.0], provenance: 'assumed: the Fig. 6 shape stretched over the acceleration 0 -> 15 m/s'}
  accel_steer_duration_s: {value: 45.0, provenance: 'assumed: covers the acceleration to 15 m/s'}
  accelerate_duration_s: {value: 50.0, provenance: 'assumed: time to reach 15 m/s at 73 N m (about 35 s) plus settling'}
