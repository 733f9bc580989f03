"""Small rotation helpers on scalars and 3-vectors, compiled with numba (used inside the dynamics kernels).

Quaternions are (w, x, y, z), Hamilton convention, and rotate body (FRD) components into NED:
v_ned = R(q) v_body.  The attitude is propagated on the group: q_{n+1} = q_n * exp(dtheta / 2), with dtheta the
body-frame rotation increment (docs/model.md, "Time integration").
"""

from __future__ import annotations

import math

import numpy as np
from .jit import generic_kernel, kernel


@kernel
def cross(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """out = a x b (out may not alias a or b)."""
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@kernel
def quat_to_matrix(q: np.ndarray, out: np.ndarray) -> None:
    """Rotation matrix of a unit quaternion (w, x, y, z): body components -> NED components."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    out[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    out[0, 1] = 2.0 * (x * y - w * z)
    out[0, 2] = 2.0 * (x * z + w * y)
    out[1, 0] = 2.0 * (x * y + w * z)
    out[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    out[1, 2] = 2.0 * (y * z - w * x)
    out[2, 0] = 2.0 * (x * z - w * y)
    out[2, 1] = 2.0 * (y * z + w * x)
    out[2, 2] = 1.0 - 2.0 * (x * x + y * y)


@generic_kernel
def quat_mul_exp(q: np.ndarray, dtheta: np.ndarray, out: np.ndarray) -> None:
    """out = q * exp(dtheta / 2), renormalised: q rotated by the body-frame rotation vector dtheta."""
    angle = math.sqrt(dtheta[0] ** 2 + dtheta[1] ** 2 + dtheta[2] ** 2)
    if angle < 1e-12:
        c, k = 1.0, 0.5
    else:
        c, k = math.cos(0.5 * angle), math.sin(0.5 * angle) / angle
    dw, dx, dy, dz = c, k * dtheta[0], k * dtheta[1], k * dtheta[2]
    w, x, y, z = q[0], q[1], q[2], q[3]
    ow = w * dw - x * dx - y * dy - z * dz
    ox = w * dx + x * dw + y * dz - z * dy
    oy = w * dy - x * dz + y * dw + z * dx
    oz = w * dz + x * dy - y * dx + z * dw
    n = math.sqrt(ow * ow + ox * ox + oy * oy + oz * oz)
    out[0], out[1], out[2], out[3] = ow / n, ox / n, oy / n, oz / n


def quat_from_euler(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Unit quaternion of the aerospace Z-Y-X sequence (yaw, then pitch, then roll)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def euler_from_quat(q: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in radians of the Z-Y-X sequence; for display only (singular at 90 deg pitch)."""
    w, x, y, z = (float(v) for v in q)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def cross3(a, b) -> np.ndarray:
    """a x b for two 3-vectors, ~30x faster than np.cross at this size (outside compiled kernels)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def rotation_matrix(q) -> np.ndarray:
    """Rotation matrix (body -> NED) of a unit quaternion (w, x, y, z), outside compiled kernels."""
    out = np.empty((3, 3))
    quat_to_matrix(np.asarray(q, dtype=float), out)
    return out
