# Sensor models of the measured topics (seed 000 section VI: two MicroStrain 3DM-GX1 and a
# potentiometer on theta_d). 3DM-GX1 numbers: MicroStrain 3DM-GX1 product data sheet
# (orientation, accelerometer and gyro specifications); the sheet's "noise" entries are read
# as white-noise densities. Where the sheet gives no number the entry says "assumed".
imu:
  accel_range_mps2: 49.03           # data sheet: +/-5 g
  accel_bias_mps2: 0.0981           # data sheet: accelerometer bias stability +/-0.010 g (1 sigma, per axis, constant per run)
  accel_noise_density_mps2_rthz: 0.0039   # data sheet: 0.4 mg/sqrt(Hz)
  accel_bits: 16                    # data sheet: 16-bit A/D over the range
  gyro_range_radps: 5.236           # data sheet: +/-300 deg/s
  gyro_bias_radps: 0.01222          # data sheet: gyro bias stability +/-0.7 deg/s
  gyro_noise_density_radps_rthz: 0.00061  # data sheet: 0.035 deg/s/sqrt(Hz)
  gyro_bits: 16
  orientation_accuracy_rad: 0.00873 # data sheet: +/-0.5 deg static accuracy, modelled as a slow error (Gauss-Markov)
  orientation_error_tau_s: 5.0      # assumed: correlation time of the orientation error (the drift-correction time constant of the sensor's own filter)
  orientation_resolution_rad: 0.001745  # data sheet: 0.1 deg
  orientation_noise_rad: 0.0        # assumed: none beyond the resolution (the sheet states none); a recording's own level: ntv_ingest.noise
potentiometer:
  noise_rad: 0.00087                # assumed: 0.05 deg rms, a conductive-plastic pot read by a 12-bit ADC
  resolution_rad: 0.000384          # assumed: 12-bit ADC over 90 deg of travel
steering:
  noise_rad: 0.00087                # assumed: as the tilt potentiometer
  resolution_rad: 0.000384
odometry:
  speed_noise_mps: 0.0              # assumed: the simulated odometry is exact; a recording's own level: ntv_ingest.noise
  yaw_rate_noise_radps: 0.0         # assumed: as the speed
odom_rate_hz: 50.0                  # CONTRACT.md
