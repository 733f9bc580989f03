"""Rotations and 3-vectors in plain float math, for the per-cycle code of both sides of the HIL link.

At this size (3 and 4 components) numpy's call overhead is most of the cost of every operation, so vectors are
tuples of floats and a rotation matrix is a tuple of its three rows; no compiled kernels either, so the firmware
starts at once.  Quaternions are (w, x, y, z), Hamilton convention, and rotate body (FRD) components into NED:
v_ned = R(q) v_body, as in the dynamics (docs/model.md).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

Vector3 = tuple[float, float, float]
Matrix3 = tuple[Vector3, Vector3, Vector3]


def rotation_matrix(q: Iterable[float]) -> Matrix3:
    """Rotation matrix (body -> NED, rows) of a unit quaternion (w, x, y, z)."""
    w, x, y, z = (float(v) for v in q)
    return (
        (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)),
        (2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)),
        (2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)),
    )


def body_to_ned(rot: Matrix3, v: Sequence[float]) -> Vector3:
    """R v: body components of ``v`` into NED, ``rot`` from :func:`rotation_matrix`."""
    (a, b, c), (d, e, f), (g, h, i) = rot
    x, y, z = v
    return a * x + b * y + c * z, d * x + e * y + f * z, g * x + h * y + i * z


def ned_to_body(rot: Matrix3, v: Sequence[float]) -> Vector3:
    """R^T v: NED components of ``v`` into body axes."""
    (a, b, c), (d, e, f), (g, h, i) = rot
    x, y, z = v
    return a * x + d * y + g * z, b * x + e * y + h * z, c * x + f * y + i * z


def cross3(a: Sequence[float], b: Sequence[float]) -> Vector3:
    """a x b for two 3-vectors."""
    return a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]


def dot3(a: Sequence[float], b: Sequence[float]) -> float:
    """a . b for two 3-vectors."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def norm3(a: Sequence[float]) -> float:
    """|a| of a 3-vector (as ``numpy.linalg.norm``: the square root of a . a)."""
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


def clip(value: float, low: float, high: float) -> float:
    """``value`` within [low, high], as ``numpy.clip`` does for one float (NaN stays NaN)."""
    return low if value < low else high if value > high else value


def euler_from_quat(q: Iterable[float]) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in radians of the Z-Y-X sequence (singular at 90 deg pitch)."""
    w, x, y, z = (float(v) for v in q)
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(min(max(2.0 * (w * y - z * x), -1.0), 1.0))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw
