"""``xsf-sitl bench --quick --json``: the documented shape that scripts read (issue #6), not its numbers.

Speed is measured by the benchmark, not asserted by a test (the machine's load varies); this checks that every
documented key is there with a sensible value, that the rows are the vehicle file as given plus 1-4 modes in every
direction, and that the step split and the lockstep exchange's split add up.  The ``--busy`` and ``px4`` rows are
not run here (slow; the px4 row needs a PX4 build).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

RESULT_KEYS = {"model", "modes_per_body", "lag_modes", "default_vehicle", "dofs", "step_s", "sim_seconds",
               "wall_seconds", "realtime_factor", "steps_per_s", "us_per_step", "assembly_us", "solve_us", "rest_us"}
LOCKSTEP_KEYS = {"model", "transport", "exchange_hz", "exchanges_per_s", "realtime_factor", "split_us"}
SPLIT_KEYS = {"wall_us", "dynamics_us", "sensors_us", "wire_us", "wait_us", "rest_us"}
RECORDING_KEYS = {"model", "sim_seconds", "recorder_percent", "logging_percent", "open_close_s", "overhead_percent"}


def test_bench_json_shape():
    proc = subprocess.run([sys.executable, "-m", "xsf_sitl", "bench", "--quick", "--json"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr  # the benchmark's autopilot processes end quietly
    report = json.loads(proc.stdout)
    assert set(report) == {"machine", "vehicle", "results", "lockstep", "recording", "peak_rss_mb"}
    rows = report["results"]
    assert all(set(r) == RESULT_KEYS for r in rows), [set(r) ^ RESULT_KEYS for r in rows]
    # the vehicle file as given (rigid; flexible 2 arm and flap modes, 1 lag mode), then 1-4 modes everywhere
    got = [(r["model"], r["modes_per_body"], r["lag_modes"], r["default_vehicle"], r["dofs"]) for r in rows]
    assert got == [("rigid", 0, 0, True, 6), ("flexible", 2, 1, True, 46), ("flexible", 1, 1, False, 30),
                   ("flexible", 2, 2, False, 54), ("flexible", 3, 3, False, 78), ("flexible", 4, 4, False, 102)]
    for r in rows:
        for key in ("step_s", "realtime_factor", "steps_per_s", "us_per_step", "assembly_us", "solve_us"):
            assert isinstance(r[key], float) and math.isfinite(r[key]) and r[key] > 0.0, (r["dofs"], key)
        assert math.isclose(r["realtime_factor"], r["step_s"] * r["steps_per_s"], rel_tol=1e-9)
        assert math.isclose(r["us_per_step"] * r["steps_per_s"], 1e6, rel_tol=1e-9)
        assert math.isclose(r["assembly_us"] + r["solve_us"] + r["rest_us"], r["us_per_step"], rel_tol=1e-9)
    assert [(r["model"], r["transport"]) for r in report["lockstep"]] == [
        ("rigid", "udp"), ("rigid", "tcp"), ("flexible", "udp"), ("flexible", "tcp")]
    for r in report["lockstep"]:
        assert set(r) == LOCKSTEP_KEYS and r["exchange_hz"] == 250.0
        assert r["exchanges_per_s"] > 0.0  # the autopilot process answered in lockstep
        assert math.isclose(r["realtime_factor"], r["exchanges_per_s"] / 250.0, rel_tol=1e-9)
        split = r["split_us"]
        assert set(split) == SPLIT_KEYS and all(split[k] > 0.0 for k in SPLIT_KEYS - {"rest_us"}), split
        # the parts add up to the wall time of an exchange, and that is the inverse of the measured rate
        assert math.isclose(sum(v for k, v in split.items() if k != "wall_us"), split["wall_us"], rel_tol=1e-9)
        assert math.isclose(split["wall_us"] * r["exchanges_per_s"], 1e6, rel_tol=1e-6)
    (recording,) = report["recording"]
    assert set(recording) == RECORDING_KEYS
    assert 0.0 < recording["logging_percent"] < recording["recorder_percent"] and recording["open_close_s"] > 0.0
    assert report["peak_rss_mb"] > 0.0

