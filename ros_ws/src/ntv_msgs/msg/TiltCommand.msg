# Tilt controller output: the target tilt angle at J_r,d (J1, between m_b1 and m_b2) and
# the torque commanded to the tilt motor.

std_msgs/Header header                  # stamp: time of the inputs this command was computed from

float64 theta_d_target                  # rad, desired tilt angle, + tilting right
float64 theta_d_measured                # rad, potentiometer reading the command was computed from
float64 torque                          # N m, commanded motor torque on m_b2 relative to m_b1, about +x

string law                              # desired-tilt law: "steering" (seed 001 eq. 7), "zero_torque", "off"

uint8 MODE_OFF = 0                      # no torque commanded
uint8 MODE_TRACKING = 1                 # PI loop tracking theta_d_target
uint8 MODE_HOLD = 2                     # an input went stale: holding the last safe target
uint8 mode
