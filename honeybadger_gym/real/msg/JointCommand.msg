# A per-joint PD command for the HoneyBadger 4.0's drives.
#
# Each drive applies, at its own rate (1 kHz):
#   tau = clip(kp * (position - q) + kd * (velocity - dq) + effort, -torque_limit, +torque_limit)
# Damping (the safe mode) is kp = 0, kd > 0, effort = 0.
# All arrays are as long as name; joints are matched by name, in any order.

# Stamp: when the command was sent.
std_msgs/Header header

# Joint names, e.g. fr_j0 fr_j1 fr_j2 fl_j0 ... rr_j2.
string[] name

# Position targets q* (rad).
float64[] position

# Velocity targets dq* (rad/s).
float64[] velocity

# Feed-forward torques (N m).
float64[] effort

# Stiffness per joint (N m / rad), >= 0.
float64[] kp

# Damping per joint (N m s / rad), >= 0.
float64[] kd
