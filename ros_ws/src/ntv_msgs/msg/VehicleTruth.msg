# Simulator ground truth (sim only; never in a "real" bag).
#
# Frames: REP 103 vehicle frame of the road: x forward along the path, y left, z up
# (road normal). The IPM roll-plane model of seed 000 works in the paper frame
# (x lateral to the left, y vertical); paper (x, y) = REP 103 (y, z).
# Roll is positive when the body leans to its right (rotation about +x forward).

std_msgs/Header header                  # stamp: sim time of this state; frame_id: the road frame

string model                            # ipm | trike | flue

# Roll of each rigid body the paper plots (seed 000 Figs. 19-22: m_b1 chassis, m_b2
# driver/frame body; trike and flue: "body").
string[] body_names
float64[] body_roll                     # rad, relative to the road normal, + leaning right
float64[] body_roll_rate                # rad/s

float64 theta_d                         # rad, tilt angle at J_r,d: m_b2 relative to m_b1, + tilting right
float64 theta_d_rate                    # rad/s

# Ground forces on each tire (seed 000 W1 front+rear, W2 right side, W3 left side).
string[] tire_names
float64[] tire_normal_force             # N, along +z (road normal), >= 0
float64[] tire_lateral_force            # N, along +y (left)
bool[] tire_contact                     # false when the tire carries no load

float64 tilt_torque                     # N m, torque of the J_r,d constraint on m_b1 about +x (seed 000 Figs. 23-24)
geometry_msgs/Vector3 j2_reaction       # N, reaction of J2 on m_b1 (seed 000 Figs. 25-26); y left, z up, x = 0

float64 lateral_acceleration            # m/s^2, path lateral acceleration v^2 kappa, + to the left
float64 max_constraint_violation        # m, largest position-level constraint residual at this state
