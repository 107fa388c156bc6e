"""Rotations of the seed's z-up world: ZXY Euler angles (eq. 1.2), quaternions and the Euler-rate map (eq. 1.6).

Quaternions are (w, x, y, z) and rotate body vectors into the world frame. Euler angles are the seed's ZXY
set: R = Rz(psi) Rx(phi) Ry(theta), phi about x (roll), theta about y (pitch), psi about z (yaw).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def quat_to_rotmat(qw: float, qx: float, qy: float, qz: float, out: np.ndarray) -> None:
    """Fill out (3x3) with the body-to-world rotation of a unit quaternion (w, x, y, z)."""
    out[0, 0] = 1.0 - 2.0 * (qy * qy + qz * qz)
    out[0, 1] = 2.0 * (qx * qy - qw * qz)
    out[0, 2] = 2.0 * (qx * qz + qw * qy)
    out[1, 0] = 2.0 * (qx * qy + qw * qz)
    out[1, 1] = 1.0 - 2.0 * (qx * qx + qz * qz)
    out[1, 2] = 2.0 * (qy * qz - qw * qx)
    out[2, 0] = 2.0 * (qx * qz - qw * qy)
    out[2, 1] = 2.0 * (qy * qz + qw * qx)
    out[2, 2] = 1.0 - 2.0 * (qx * qx + qy * qy)


@njit(cache=True)
def euler_zxy_to_rotmat(phi: float, theta: float, psi: float, out: np.ndarray) -> None:
    """Fill out (3x3) with W_R_B of eq. 1.2 for roll phi, pitch theta, yaw psi (rad)."""
    cph, sph = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cps, sps = math.cos(psi), math.sin(psi)
    out[0, 0] = cps * cth - sph * sps * sth
    out[0, 1] = -cph * sps
    out[0, 2] = cps * sth + cth * sph * sps
    out[1, 0] = sps * cth + sph * cps * sth
    out[1, 1] = cph * cps
    out[1, 2] = sps * sth - cps * cth * sph
    out[2, 0] = -cph * sth
    out[2, 1] = sph
    out[2, 2] = cph * cth


@njit(cache=True)
def rotmat_to_euler_zxy(rot: np.ndarray) -> tuple[float, float, float]:
    """ZXY Euler angles (phi, theta, psi) in rad of a rotation matrix; phi in [-pi/2, pi/2]."""
    s = rot[2, 1]
    if s > 1.0:
        s = 1.0
    elif s < -1.0:
        s = -1.0
    phi = math.asin(s)
    theta = math.atan2(-rot[2, 0], rot[2, 2])
    psi = math.atan2(-rot[0, 1], rot[1, 1])
    return phi, theta, psi


@njit(cache=True)
def euler_zxy_to_quat(phi: float, theta: float, psi: float) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z) of Rz(psi) Rx(phi) Ry(theta)."""
    cz, sz = math.cos(0.5 * psi), math.sin(0.5 * psi)
    cx, sx = math.cos(0.5 * phi), math.sin(0.5 * phi)
    cy, sy = math.cos(0.5 * theta), math.sin(0.5 * theta)
    # qz * qx
    w1 = cz * cx
    x1 = cz * sx
    y1 = sz * sx
    z1 = sz * cx
    # (qz * qx) * qy
    w = w1 * cy - y1 * sy
    x = x1 * cy - z1 * sy
    y = w1 * sy + y1 * cy
    z = z1 * cy + x1 * sy
    return w, x, y, z


@njit(cache=True)
def quat_to_euler_zxy(qw: float, qx: float, qy: float, qz: float) -> tuple[float, float, float]:
    """ZXY Euler angles (phi, theta, psi) in rad of a unit quaternion (w, x, y, z)."""
    r21 = 2.0 * (qy * qz + qw * qx)
    r20 = 2.0 * (qx * qz - qw * qy)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    r01 = 2.0 * (qx * qy - qw * qz)
    r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
    if r21 > 1.0:
        r21 = 1.0
    elif r21 < -1.0:
        r21 = -1.0
    return math.asin(r21), math.atan2(-r20, r22), math.atan2(-r01, r11)


@njit(cache=True)
def euler_rates_from_body(
    phi: float, theta: float, p: float, q: float, r: float
) -> tuple[float, float, float]:
    """Euler-angle rates (rad/s) from body rates p, q, r (rad/s): the inverse map of eq. 1.6."""
    cph = math.cos(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    tph = math.tan(phi)
    phid = cth * p + sth * r
    thetad = sth * tph * p + q - cth * tph * r
    psid = (-sth * p + cth * r) / cph
    return phid, thetad, psid


@njit(cache=True)
def body_from_euler_rates(
    phi: float, theta: float, phid: float, thetad: float, psid: float
) -> tuple[float, float, float]:
    """Body rates p, q, r (rad/s) from Euler-angle rates (rad/s): eq. 1.6 (erratum 1: no dots on p, q, r)."""
    cph, sph = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    p = cth * phid - cph * sth * psid
    q = thetad + sph * psid
    r = sth * phid + cph * cth * psid
    return p, q, r


@njit(cache=True)
def body_acc_from_euler(
    phi: float, theta: float, phid: float, thetad: float, psid: float,
    phidd: float, thetadd: float, psidd: float,
) -> tuple[float, float, float]:
    """Body angular acceleration (rad/s^2) that realises Euler accelerations: T(W) W'' + T'(W, W') W'."""
    cph, sph = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    pd = cth * phidd - cph * sth * psidd
    qd = thetadd + sph * psidd
    rd = sth * phidd + cph * cth * psidd
    # time derivative of T applied to the Euler rates
    pd += -sth * thetad * phid + (sph * sth * phid - cph * cth * thetad) * psid
    qd += cph * phid * psid
    rd += cth * thetad * phid + (-sph * cth * phid - cph * sth * thetad) * psid
    return pd, qd, rd


def euler_zxy_from_quat_array(quat_wxyz: np.ndarray) -> np.ndarray:
    """Vectorised ZXY Euler angles (N x 3, rad) of N quaternions (N x 4, w x y z); for analysis, not the loop."""
    q = np.atleast_2d(np.asarray(quat_wxyz, dtype=float))
    out = np.empty((q.shape[0], 3))
    for i in range(q.shape[0]):
        out[i] = quat_to_euler_zxy(q[i, 0], q[i, 1], q[i, 2], q[i, 3])
    return out
