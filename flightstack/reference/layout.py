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

# The attitude reference of the direct inner-loop path (SET_ATTITUDE_TARGET, the stick modes): world z-up, ZXY
# Euler angles as the seed's eq. 1.2, body rates FLU, SI units. A_EULER .. A_EULER + 9 has the layout of the
# attitude command the position path builds (angles, Euler rates, Euler accelerations).
A_EULER = 0  # commanded phi, theta, psi, rad
A_EULER_RATE = 3  # their rates (feed-forward), rad/s
A_EULER_ACC = 6  # their accelerations (feed-forward), rad/s^2
A_BODY_RATE = 9  # commanded body rates p, q, r (FLU), rad/s (rate mode)
A_THRUST = 12  # commanded collective thrust u1 along body z, N
A_RATE_ONLY = 13  # 1: track A_BODY_RATE (attitude ignored), 0: track A_EULER
A_SIZE = 14
