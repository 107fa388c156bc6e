"""State estimation: an error-state EKF fusing the IMU with GPS, barometer, magnetometer or motion capture.

See flightstack.estimation.ekf for the model, the array layouts and the tuning (EkfSpec).
"""

from flightstack.estimation.ekf import (
    D_SIZE,
    E_SIZE,
    HIST_LEN,
    ST_SIZE,
    WORK_SHAPE,
    EkfSpec,
    ekf_arrays,
    ekf_fuse_baro,
    ekf_fuse_gps_pos,
    ekf_fuse_gps_vel,
    ekf_fuse_mag,
    ekf_fuse_mocap,
    ekf_fuse_zero_velocity,
    ekf_init,
    ekf_observe,
    ekf_predict,
    ekf_status,
)

__all__ = [
    "D_SIZE",
    "E_SIZE",
    "HIST_LEN",
    "ST_SIZE",
    "WORK_SHAPE",
    "EkfSpec",
    "ekf_arrays",
    "ekf_fuse_baro",
    "ekf_fuse_gps_pos",
    "ekf_fuse_gps_vel",
    "ekf_fuse_mag",
    "ekf_fuse_mocap",
    "ekf_fuse_zero_velocity",
    "ekf_init",
    "ekf_observe",
    "ekf_predict",
    "ekf_status",
]
