"""Rotations in plain numpy for the autopilot's side (no compiled kernels, so the firmware starts at once).

Quaternions are (w, x, y, z), Hamilton convention, and rotate body (FRD) components into NED:
v_ned = R(q) v_body, as in the dynamics (docs/model.md).
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np


def rotation_matrix(q: Iterable[float]) -> np.ndarray:
    """Rotation matrix (body -> NED) of a unit quaternion (w, x, y, z)."""
    w, x, y, z = (float(v) for v in q)
    return np.array([
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
    ])


def cross3(a, b) -> np.ndarray:
    """a x b for two 3-vectors, ~30x faster than np.cross at this size."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def euler_from_quat(q: Iterable[float]) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in radians of the Z-Y-X sequence (singular at 90 deg pitch)."""
    w, x, y, z = (float(v) for v in q)
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(min(max(2.0 * (w * y - z * x), -1.0), 1.0))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw
