"""The built-in firmware flies urban_square as PX4's mission mode does (issue #13): on its own estimate against its
set-points, and on the true state when it flies on ground truth.

Bounds (the issue's): altitude within 0.10 m of the mission's once the climb has ended, corner overshoot at most
0.3 m, path rms at most 0.25 m; every flight lands and disarms.  Measured by tools/tracking_check.py (definitions
there) over real MAVLink, the firmware in its own process.  Rigid model (a flight takes about a minute here, the
flexible one several); three seeds on the estimate, one on ground truth.  Slow: ``-m "not slow"`` leaves them out.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "missions" / "urban_square.plan"
ALTITUDE_M = 0.10
OVERSHOOT_M = 0.3
PATH_RMS_M = 0.25

pytestmark = pytest.mark.slow


def _tracking_check():
    spec = importlib.util.spec_from_file_location("tracking_check", ROOT / "tools" / "tracking_check.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("tracking_check", module)  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def _check(figures, what: str) -> None:
    assert figures.altitude_error_m <= ALTITUDE_M, f"{what}: altitude off by {figures.altitude_error_m:.3f} m"
    assert figures.overshoot_m <= OVERSHOOT_M, f"{what}: corner overshoot {figures.overshoot_m:.3f} m"
    assert figures.path_rms_m <= PATH_RMS_M, f"{what}: path rms {figures.path_rms_m:.3f} m"


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_estimate_tracks_the_mission(seed: int) -> None:
    result = _tracking_check().measure(MISSION, "rigid", seed)
    print(f"seed {seed}: estimate {result.estimate.row()}; true {result.truth.row()}")
    assert result.summary.completed, result.summary.reason
    _check(result.estimate, f"seed {seed}, estimate")


def test_true_path_on_ground_truth() -> None:
    result = _tracking_check().measure(MISSION, "rigid", 0, ground_truth=True)
    print(f"seed 0 on ground truth: true {result.truth.row()}")
    assert result.summary.completed, result.summary.reason
    _check(result.truth, "seed 0, ground truth")
