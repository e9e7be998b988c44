# Trike (seed 001, Furuichi et al. 2012): parameters of the switching model.
# The seed gives NO numeric vehicle data; every number here is an assumption for a
# one-seat, one-front/two-rear-wheel tilting commuter of the Toyota i-Road / Equos class,
# or a reading of the seed. Each entry: value (SI) and provenance.
model: trike
parameters:
  mass_kg: {value: 300.0, provenance: 'assumed: one-seat electric NTV of the i-Road class (about 230 kg) plus a 70 kg driver'}
  ixx_kgm2: {value: 45.0, provenance: 'assumed: roll inertia about the COG, radius of gyration 0.39 m for a 1.4 m tall body'}
  iyy_kgm2: {value: 130.0, provenance: 'assumed: pitch inertia, radius of gyration 0.66 m over a 2.3 m long vehicle'}
  izz_kgm2: {value: 115.0, provenance: 'assumed: yaw inertia, radius of gyration 0.62 m'}
  cog_height_m: {value: 0.5, provenance: 'assumed: h of seed 001 Fig. 2; seated driver low in a narrow body (tuned from 0.55 with the track, same reason)'}
  l_f_m: {value: 1.0, provenance: 'assumed: l_f of seed 001 Fig. 2; 62 % of the weight on the rear axle (battery and motor at the rear)'}
  l_r_m: {value: 0.6, provenance: 'assumed: l_r of seed 001 Fig. 2; wheelbase l = 1.6 m'}
  track_m: {value: 0.9, provenance: 'assumed: b of seed 001 Fig. 2; narrow rear track (i-Road class 0.87 m). Tuned from 0.7: with 0.7 and 0.8 m the vehicle lifted a wheel at 30 km/h, against seed 001 Fig. 17'}
  cornering_stiffness_front_n_per_rad: {value: 14000.0, provenance: 'assumed: about 13 times the static front load per rad, a small-car tire'}
  cornering_stiffness_rear_n_per_rad: {value: 24000.0, provenance: 'assumed: about 13 times the static rear load per rad (two tires)'}
  friction_coefficient: {value: 1.0, provenance: 'assumed: dry asphalt peak friction; caps the lateral force at mu times the static axle load (tanh)'}
  gravity_mps2: {value: 9.81, provenance: 'standard gravity'}
  tilt_max_rad: {value: 0.45, provenance: 'assumed: mechanical tilt range +-26 deg; eq. (7) reference clipped to it'}
  tilt_motor_tau_s: {value: 0.08, provenance: 'assumed: time constant (tuned in 0.06-0.12 s) of the second-order tilt motor model 1/(s (tau s + 1)) of seed 001 IV (identified offline in the seed, value not given)'}
  tilt_rate_max_radps: {value: 1.2, provenance: 'assumed: maximum tilt rate of the actuator (about 70 deg/s), smooth tanh saturation of the motor command'}
  tilt_kp_per_s: {value: 5.0, provenance: 'assumed: PI gain (seed 001 IV: conventional PI); with tau = 0.12 s gives a tilt loop bandwidth of about 1 Hz, damping about 0.6'}
  tilt_ki_per_s2: {value: 3.0, provenance: 'assumed: PI integral gain, removes the steady tilt error'}
  fall_angle_rad: {value: 0.6, provenance: 'assumed: lift angle beta at which the body touches the ground (T4, fallen); beyond the COG-over-edge angle so a fall is irreversible'}
  elk_lane_offset_m: {value: 2.0, provenance: 'assumed: ISO 3888-2 side-lane offset for a 0.9 m wide vehicle, using the lane widths (seed 001 Fig. 16 missing)'}
  elk_change1_center_m: {value: 18.75, provenance: 'assumed: ISO 3888-2 section 2 (12 to 25.5 m) centre'}
  elk_change1_width_m: {value: 4.5, provenance: 'assumed: tanh lane change, 10-90 % over 10 m, inside ISO section 2'}
  elk_change2_center_m: {value: 42.0, provenance: 'assumed: inside ISO 3888-2 section 4 (36.5 to 49 m), 0.75 m before its centre (driver starts the return early); tuned in 40.5-42.75 toward the seed 2.4 s T2->T1'}
  elk_change2_width_m: {value: 4.5, provenance: 'assumed: tanh lane change back, 10-90 % over 10 m, inside ISO section 4'}
  elk_course_length_m: {value: 61.0, provenance: 'ISO 3888-2 course length (sections 1-5: 12 + 13.5 + 11 + 12.5 + 12 m); the run lasts course / speed + settle'}
  elk_settle_s: {value: 1.5, provenance: 'assumed: time after the course end to see the vehicle settle or fall'}
  turn_start_s: {value: 1.0, provenance: 'assumed: straight run before the sharp left turn of seed 001 IV-B (Fig. 14 missing)'}
  turn_rise_s: {value: 0.08, provenance: 'assumed: "turns on a dime": steering step of about 0.3 s rise (tanh width)'}
  turn_steer_rad: {value: 0.45, provenance: 'assumed: sharp left steering; at 20 km/h kinematic lateral acceleration 0.95 g'}
  turn_duration_s: {value: 5.0, provenance: 'assumed: covers the lift (about 1 s, seed 001 IV-B) and the fall'}
