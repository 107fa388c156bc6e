"""Layout of the reference array a controller receives (world z-up, SI units)."""

R_POS = 0  # position, m
R_VEL = 3  # velocity, m/s
R_ACC = 6  # acceleration, m/s^2
R_JERK = 9  # jerk, m/s^3
R_SNAP = 12  # snap, m/s^4
R_YAW = 15  # yaw (ZXY psi), rad
R_YAW_RATE = 16  # rad/s
R_YAW_ACC = 17  # rad/s^2
R_SIZE = 18
