"""The built-in firmware flies urban_square as PX4's mission mode does (issue #13): on its own estimate against its
set-points, and on the true state when it flies on ground truth; every flight lands at the mission's end point and
ends upright.

Bounds (the issue's): altitude within 0.10 m of the mission's once the climb has ended, corner overshoot at most
0.3 m, path rms at most 0.25 m; every flight lands and disarms.  Measured by tools/tracking_check.py (definitions
there) over real MAVLink, the firmware in its own process.  Rigid model (a flight takes about a minute here, the
flexible one several); three seeds on the estimate (1, 2 and 6: the seeds of issue #4, which once flipped at
touch-down or never disarmed from an attitude estimate that drifted 5-10 deg), one on ground truth.  Slow: ``-m "not slow"`` leaves them out.
The set-point generator's own limits are checked first, in a few milliseconds.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from firmware_bridge.trajectory import Limits, PositionSmoothing, max_speed_from_distance

from .helpers import last_point_ned

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "missions" / "urban_square.plan"
ALTITUDE_M = 0.10
OVERSHOOT_M = 0.3
PATH_RMS_M = 0.25
LANDING_TOL_M = 2.0  # the firmware lands where its estimate says: GPS noise ~0.3 m and its wander, plus drift
UPRIGHT_DEG = 3.0  # resting on its four feet on flat ground: roll and pitch are the gear's tilt, ~0


def _tracking_check():
    spec = importlib.util.spec_from_file_location("tracking_check", ROOT / "tools" / "tracking_check.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("tracking_check", module)  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def _landed_upright(result, what: str) -> None:
    landed = result.truth_track[-1, 1:3]
    target = last_point_ned(MISSION)
    assert np.linalg.norm(landed - target) < LANDING_TOL_M, f"{what}: landed at {landed}, mission ends at {target}"
    roll, pitch = result.final_roll_pitch_deg
    assert abs(roll) < UPRIGHT_DEG and abs(pitch) < UPRIGHT_DEG, f"{what}: ends at roll {roll:.1f}, pitch {pitch:.1f}"


def _check(figures, what: str) -> None:
    assert figures.altitude_error_m <= ALTITUDE_M, f"{what}: altitude off by {figures.altitude_error_m:.3f} m"
    assert figures.overshoot_m <= OVERSHOOT_M, f"{what}: corner overshoot {figures.overshoot_m:.3f} m"
    assert figures.path_rms_m <= PATH_RMS_M, f"{what}: path rms {figures.path_rms_m:.3f} m"


LIMITS = Limits(cruise_m_s=2.0, up_m_s=1.0, down_m_s=0.7, acc_hor_m_s2=1.5, acc_up_m_s2=2.0, acc_down_m_s2=1.5,
                jerk_m_s3=4.0, cross_track_gain=0.5, max_error_m=2.0)


@pytest.mark.parametrize("speed", [0.3, 1.0, 2.0, 5.0])
def test_braking_speed_stops_within_the_distance(speed: float) -> None:
    """Reference: a stop from v with acceleration a and jerk j (acceleration ramped up, held, ramped down) takes
    v^2 / (2 a) + v a / (2 j) when v >= a^2 / j, else v sqrt(v / j); the speed allowed at a distance must stop
    within it (PX4's formula keeps a margin: it is v^2 / (2 a) + 2 a v / j)."""
    a, j = LIMITS.acc_hor_m_s2, LIMITS.jerk_m_s3
    stop = speed**2 / (2 * a) + speed * a / (2 * j) if speed >= a * a / j else speed * np.sqrt(speed / j)
    allowed = max_speed_from_distance(j, a, stop, 0.0)
    assert allowed <= speed + 1e-9
    assert max_speed_from_distance(j, a, speed**2 / (2 * a) + 2 * a * speed / j, 0.0) == pytest.approx(speed)


def test_generator_keeps_its_limits_and_stops_on_the_waypoint() -> None:
    """A 10 m diagonal leg climbing 1 m, at 250 Hz: speed (to 0.5 %), acceleration and jerk within the limits
    (horizontal and vertical ones), the set-point on the leg (to 1 mm: the acceleration is one vector along it,
    rounding only), at rest on the waypoint within 5 cm (where it snaps to it), never past it."""
    dt, start, target = 0.004, np.zeros(3), np.array([8.0, 6.0, -1.0])
    gen = PositionSmoothing()
    gen.reset(start)
    u = (target - start) / np.linalg.norm(target - start)
    last_acc, t, worst_off_leg = np.zeros(3), 0.0, 0.0
    while not gen.arrived(target) and t < 30.0:
        gen.update(dt, start, target, 0.0, LIMITS, gen.position)  # the vehicle on its set-point
        t += dt
        if gen.arrived(target):
            break  # snapped to rest on the waypoint: the one step that is not jerk-limited
        # 0.5 %: at 4 ms steps the jerk-limited tracking overshoots its wanted velocity by a few mm/s
        assert np.linalg.norm(gen.velocity[:2]) <= LIMITS.cruise_m_s * 1.005
        assert -LIMITS.up_m_s - 1e-6 <= gen.velocity[2] <= LIMITS.down_m_s + 1e-6
        assert (np.abs(gen.acceleration[:2]) <= LIMITS.acc_hor_m_s2 + 1e-9).all()
        assert -LIMITS.acc_up_m_s2 - 1e-9 <= gen.acceleration[2] <= LIMITS.acc_down_m_s2 + 1e-9
        assert (np.abs(gen.acceleration - last_acc) <= LIMITS.jerk_m_s3 * dt + 1e-9).all()
        last_acc = gen.acceleration.copy()
        off_leg = gen.position - start - u * float((gen.position - start) @ u)
        worst_off_leg = max(worst_off_leg, float(np.linalg.norm(off_leg)))
        assert float((target - gen.position) @ u) > -0.01  # not past the waypoint
    assert gen.arrived(target) and np.array_equal(gen.position, target)
    assert worst_off_leg < 1e-3, worst_off_leg
    assert t < 12.0  # 10.05 m at 2 m/s with 1.5 m/s^2: about 8 s


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 6])
def test_estimate_tracks_the_mission(seed: int) -> None:
    result = _tracking_check().measure(MISSION, "rigid", seed)
    print(f"seed {seed}: estimate {result.estimate.row()}; true {result.truth.row()}")
    assert result.summary.completed, result.summary.reason
    _check(result.estimate, f"seed {seed}, estimate")
    _landed_upright(result, f"seed {seed}")


@pytest.mark.slow
def test_true_path_on_ground_truth() -> None:
    result = _tracking_check().measure(MISSION, "rigid", 0, ground_truth=True)
    print(f"seed 0 on ground truth: true {result.truth.row()}")
    assert result.summary.completed, result.summary.reason
    _check(result.truth, "seed 0, ground truth")
    _landed_upright(result, "seed 0, ground truth")
