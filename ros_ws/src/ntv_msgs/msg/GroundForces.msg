# Forces from the ground on each tire of the IPM vehicle, estimated from two IMUs and the
# theta_d potentiometer by seed 000 section IV: 3 Hz low-pass, six-link kinematics
# (6)-(13), equivalent springs (F1)-(F4), equilibrium (F5)-(F11), friction (F12)-(F19).
#
# Frame: REP 103 vehicle frame: x forward, y left, z up. The paper's Appendix F uses
# x lateral, y vertical, z longitudinal: paper (x, y, z) = REP 103 (y, z, x).

std_msgs/Header header                  # stamp: that of the IMU sample these forces belong to

geometry_msgs/Vector3 front             # N, force from the ground on the front tire (F_zf, F_xf, F_yf)
geometry_msgs/Vector3 rear              # N, rear castor tire (F_zr, F_xr, F_yr)
geometry_msgs/Vector3 left              # N, left side tire (F_zsl, F_xsl, F_ysl)
geometry_msgs/Vector3 right             # N, right side tire (F_zsr, F_xsr, F_ysr)

float64 f1                              # N, front equivalent spring internal force (F5)
float64 f2                              # N, rear equivalent spring internal force (F6)
float64 f3                              # N, left equivalent spring internal force (F7)
float64 f4                              # N, right equivalent spring internal force (F8)

float64 heave                           # m, Delta z: vertical displacement of point O, + up
float64 pitch                           # rad, psi: pitch of the cross from spring deflection
float64 roll_deflection                 # rad, Delta phi: roll of the cross from spring deflection

bool front_contact                      # false when that tire's normal force was reset to zero
bool rear_contact
bool left_contact
bool right_contact

# Inputs after the low-pass filter, and the six-link kinematics they give.
geometry_msgs/Vector3 acceleration      # m/s^2, filtered specific force at the mass centre, vehicle frame
float64 theta_d                         # rad, filtered tilt angle, + tilting right
float64 theta_m                         # rad, (12): angle of the line M-J1 from the road normal
float64 l_mo                            # m, (13): distance from M to J1

string method                           # estimator: "paper" (3 Hz low-pass) or "kalman"

uint8 STATUS_OK = 0
uint8 STATUS_TIRE_LIFTED = 1            # at least one tire reset to zero and the system solved without it
uint8 STATUS_NO_LOAD = 2                # measured vertical specific force too small: all forces zero
uint8 STATUS_SINGULAR = 3               # equations singular at this sample: last valid solution held
uint8 status
