"""Jerk-limited set-point generator for the auto modes (as PX4's PositionSmoothing in FlightTaskAuto).

The set-point (position, velocity, acceleration, NED) is a state of its own, moved each cycle towards a target
along the leg from the previous waypoint, so that the controller gets a smooth position with its velocity and
acceleration as feed-forward instead of a point that jumps from waypoint to waypoint.

Each cycle:
- the wanted velocity points along the leg ``start -> target`` with the largest speed from which the set-point can
  still slow down to ``final_speed`` at the target with acceleration ``a`` and jerk ``j`` (PX4's
  ``math::trajectory::computeMaxSpeedFromDistance``)::

      v_max(d) = (-b + sqrt(b^2 + 8 a d + 4 v_f^2)) / 2,   b = 4 a^2 / j

  capped at the cruise speed (horizontal) and the climb or descent rate (vertical), plus ``MPC_XY_TRAJ_P`` times
  the set-point's offset from the leg (back onto the line);
- the velocity follows the wanted one with bounded acceleration and jerk: the acceleration vector moves at rate
  ``j`` at most towards ``e / |e| min(a, sqrt(2 j |e|))`` (``e`` the velocity still to gain: ramping the
  acceleration down at ``j`` then ends exactly at the wanted velocity; one law for the vector, so a straight leg
  is flown straight, as PX4 gets by synchronising its per-axis profiles), ``a`` the acceleration allowed along
  the leg (MPC_ACC_HOR horizontally, MPC_ACC_UP_MAX / MPC_ACC_DOWN_MAX vertically), then each direction clipped
  to its own limit;
- horizontally the set-point waits for the vehicle when it is more than ``MPC_XY_ERR_MAX`` ahead of it.

The speed at a waypoint flown through (PX4's ``computeMaxSpeedInWaypoint``: ``sqrt(a r tan(alpha / 2))`` for the
angle ``alpha`` between the legs, ``r`` the acceptance radius) is chosen by the commander.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from xsf_sitl.wire.rotation import clip

ARRIVED_M = 0.05  # the set-point has arrived at a target it stops at: this close ...
ARRIVED_M_S = 0.1  # ... and this slow


@dataclass(frozen=True)
class Limits:
    """Kinematic limits of the set-point (SI; NED, so climbing is a negative vertical velocity)."""

    cruise_m_s: float  # horizontal speed
    up_m_s: float
    down_m_s: float
    acc_hor_m_s2: float
    acc_up_m_s2: float
    acc_down_m_s2: float
    jerk_m_s3: float
    cross_track_gain: float  # [1/s]
    max_error_m: float  # horizontal distance the set-point may lead the vehicle by


def max_speed_from_distance(jerk: float, accel: float, distance: float, final_speed: float) -> float:
    """The largest speed from which a jerk-limited braking reaches ``final_speed`` within ``distance``."""
    b = 4.0 * accel * accel / jerk
    c = -2.0 * accel * max(distance, 0.0) - final_speed * final_speed
    return 0.5 * (-b + math.sqrt(b * b - 4.0 * c))


def max_speed_in_waypoint(angle_rad: float, accel: float, radius: float) -> float:
    """Speed through a waypoint where the path turns by ``pi - angle_rad`` (``angle_rad`` between the legs:
    pi straight on, 0 back the same way)."""
    return math.sqrt(accel * radius * math.tan(max(angle_rad, 0.0) / 2.0))


class PositionSmoothing:
    """The set-point state and its update (module docstring).

    ``position``, ``velocity`` and ``acceleration`` are numpy 3-vectors (NED); ``update`` works on their components
    as floats (numpy's call overhead is most of the cost at this size) and stores new arrays."""

    def __init__(self) -> None:
        self.position = np.zeros(3)
        self.velocity = np.zeros(3)
        self.acceleration = np.zeros(3)

    def reset(self, position: Sequence[float], velocity: Sequence[float] | None = None) -> None:
        """Start from the vehicle's state (at rest if no velocity given)."""
        self.position = np.array(position, dtype=float)
        self.velocity = np.zeros(3) if velocity is None else np.array(velocity, dtype=float)
        self.acceleration = np.zeros(3)

    def arrived(self, target: Sequence[float]) -> bool:
        return _arrived(self.position.tolist(), self.velocity.tolist(), _floats(target))

    def update(self, dt: float, start: Sequence[float], target: Sequence[float], final_speed: float,
               limits: Limits, vehicle_position: Sequence[float], descent_m_s: float | None = None) -> None:
        """One cycle towards ``target`` on the leg from ``start``; ``descent_m_s``: descend at this rate instead of
        going to the target's height (landing; the vertical set-point then follows the vehicle)."""
        start, target, vehicle = _floats(start), _floats(target), _floats(vehicle_position)
        position, velocity, acceleration = self.position.tolist(), self.velocity.tolist(), self.acceleration.tolist()
        wanted, accel = _wanted_velocity(position, start, target, final_speed, limits)
        if descent_m_s is not None:
            wanted[2] = descent_m_s
            position[2] = vehicle[2]
            accel = min(limits.acc_hor_m_s2, limits.acc_down_m_s2)
        if math.hypot(position[0] - vehicle[0], position[1] - vehicle[1]) > limits.max_error_m:  # the vehicle
            wanted[0] = wanted[1] = 0.0  # lags: the set-point waits for it
        # one vector law (not one per axis, which would bend a diagonal leg: each axis would reach its share
        # of the speed at its own time)
        e = [wanted[i] - velocity[i] for i in range(3)]
        size = _norm(e)
        if size > 1e-9:
            scale = min(accel, math.sqrt(2.0 * limits.jerk_m_s3 * size))
            goal = [v / size * scale for v in e]
        else:
            goal = [0.0, 0.0, 0.0]
        change = [goal[i] - acceleration[i] for i in range(3)]
        step = limits.jerk_m_s3 * dt
        if _norm(change) > step:
            shrink = step / _norm(change)
            change = [v * shrink for v in change]
        acceleration = [acceleration[i] + change[i] for i in range(3)]
        horizontal = math.sqrt(acceleration[0] * acceleration[0] + acceleration[1] * acceleration[1])
        if horizontal > limits.acc_hor_m_s2:  # each direction within its own limit
            shrink = limits.acc_hor_m_s2 / horizontal
            acceleration[0], acceleration[1] = acceleration[0] * shrink, acceleration[1] * shrink
        acceleration[2] = clip(acceleration[2], -limits.acc_up_m_s2, limits.acc_down_m_s2)
        for i in range(3):
            position[i] += velocity[i] * dt + 0.5 * acceleration[i] * dt * dt
            velocity[i] += acceleration[i] * dt
        if final_speed == 0.0 and descent_m_s is None and _arrived(position, velocity, target):
            self.reset(target)  # at rest on a stop (the last centimetres would take long at the braking's rate)
        else:
            self.position, self.velocity, self.acceleration = np.array(position), np.array(velocity), np.array(
                acceleration)


def _floats(v: Sequence[float]) -> list[float]:
    return v.tolist() if isinstance(v, np.ndarray) else [float(x) for x in v]


def _norm(v: Sequence[float]) -> float:
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


def _arrived(position: Sequence[float], velocity: Sequence[float], target: Sequence[float]) -> bool:
    """The set-point at rest on ``target``: within ARRIVED_M of it and slower than ARRIVED_M_S."""
    return (_norm([position[i] - target[i] for i in range(3)]) < ARRIVED_M and _norm(velocity) < ARRIVED_M_S)


def _wanted_velocity(position: list[float], start: list[float], target: list[float], final_speed: float,
                     limits: Limits) -> tuple[list[float], float]:
    """The wanted velocity of the set-point at ``position`` and the acceleration allowed along the leg."""
    leg = [target[i] - start[i] for i in range(3)]
    length = _norm(leg)
    to_target = [target[i] - position[i] for i in range(3)]
    if length < 1e-6:  # no leg (a waypoint at the previous one): straight to the target
        leg, length = to_target, _norm(to_target)
        if length < 1e-6:
            return [0.0, 0.0, 0.0], limits.acc_hor_m_s2
    u = [v / length for v in leg]
    # the limits along u: each component within its own
    hor, ver = math.sqrt(u[0] * u[0] + u[1] * u[1]), abs(u[2])
    climb = u[2] < 0.0
    speed_max = min(limits.cruise_m_s / hor if hor > 1e-6 else math.inf,
                    (limits.up_m_s if climb else limits.down_m_s) / ver if ver > 1e-6 else math.inf)
    acc_ver = limits.acc_up_m_s2 if climb else limits.acc_down_m_s2
    accel = min(limits.acc_hor_m_s2 / hor if hor > 1e-6 else math.inf, acc_ver / ver if ver > 1e-6 else math.inf)
    along = to_target[0] * u[0] + to_target[1] * u[1] + to_target[2] * u[2]  # still to go along the leg
    # (negative: past the target)
    speed = min(speed_max, max_speed_from_distance(limits.jerk_m_s3, accel, abs(along), final_speed))
    if along < 0.0 and final_speed == 0.0:
        speed = -speed  # past a stop: back to it
    offset = clip(sum((position[i] - start[i]) * u[i] for i in range(3)), 0.0, length)
    gain = limits.cross_track_gain
    return [u[i] * speed + gain * (start[i] + u[i] * offset - position[i]) for i in range(3)], accel
