"""``xsf-sitl bench --quick --json``: the documented shape that scripts read (issue #6), not its numbers.

Speed is measured by the benchmark, not asserted by a test (the machine's load varies); this checks that every
documented key is there with a sensible value, that the rows are the vehicle file as given plus 1-4 modes in every
direction, and that the step split and the lockstep exchange's split add up.  The ``--busy`` and ``px4`` rows are
not run here (slow; the px4 row needs a PX4 build).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import pytest

RESULT_KEYS = {"model", "modes_per_body", "lag_modes", "default_vehicle", "dofs", "step_s", "sim_seconds",
               "wall_seconds", "realtime_factor", "steps_per_s", "us_per_step", "assembly_us", "aero_us", "solve_us",
               "rest_us"}
LOCKSTEP_KEYS = {"model", "transport", "exchange_hz", "exchanges_per_s", "realtime_factor", "split_us"}
SPLIT_KEYS = {"wall_us", "dynamics_us", "sensors_us", "wire_us", "wait_us", "rest_us"}
RECORDING_KEYS = {"model", "sim_seconds", "recorder_percent", "logging_percent", "open_close_s", "overhead_percent"}


def test_bench_json_shape():
    env = {k: v for k, v in os.environ.items() if k != "XSF_PX4_BUILD"}  # no px4 row here
    proc = subprocess.run([sys.executable, "-m", "xsf_sitl", "bench", "--quick", "--json"],
                          capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr  # the benchmark's autopilot processes end quietly
    report = json.loads(proc.stdout)
    assert set(report) == {"machine", "vehicle", "results", "lockstep", "recording", "peak_rss_mb"}
    rows = report["results"]
    assert all(set(r) == RESULT_KEYS for r in rows), [set(r) ^ RESULT_KEYS for r in rows]
    # the vehicle file as given (rigid; flexible 2 arm and flap modes, 1 lag mode), then 1-4 modes everywhere; each
    # arm also twists (one torsion coordinate)
    got = [(r["model"], r["modes_per_body"], r["lag_modes"], r["default_vehicle"], r["dofs"]) for r in rows]
    assert got == [("rigid", 0, 0, True, 6), ("flexible", 2, 1, True, 50), ("flexible", 1, 1, False, 34),
                   ("flexible", 2, 2, False, 58), ("flexible", 3, 3, False, 82), ("flexible", 4, 4, False, 106)]
    for r in rows:
        for key in ("step_s", "realtime_factor", "steps_per_s", "us_per_step", "assembly_us", "solve_us"):
            assert isinstance(r[key], float) and math.isfinite(r[key]) and r[key] > 0.0, (r["dofs"], key)
        assert math.isclose(r["realtime_factor"], r["step_s"] * r["steps_per_s"], rel_tol=1e-9)
        assert math.isclose(r["us_per_step"] * r["steps_per_s"], 1e6, rel_tol=1e-9)
        assert math.isclose(r["assembly_us"] + r["solve_us"] + r["rest_us"], r["us_per_step"], rel_tol=1e-9)
        assert 0.0 <= r["aero_us"] <= r["assembly_us"]  # a part of the assembly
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



PX4_BUILD = os.environ.get("XSF_PX4_BUILD", "")


@pytest.mark.skipif(not os.path.isfile(os.path.join(PX4_BUILD, "bin", "px4")),
                    reason="no PX4 SITL build: set XSF_PX4_BUILD (README \"Fly it with PX4 SITL\")")
def test_bench_px4_row_flies_the_whole_run():
    """The px4 row (rigid, for speed: ~30 s): PX4 armed, took off, held, landed and disarmed; the split adds up."""
    from xsf_sitl.commands.bench import bench_px4
    from xsf_sitl.vehicle import default_vehicle_path, load_vehicle

    row = bench_px4(PX4_BUILD, load_vehicle(default_vehicle_path()), "rigid", timeout_s=300.0)
    assert row["flight"] == "done", row
    # boot (a few s) + take-off + the 10 s hold + landing: well over 15 s simulated
    assert row["sim_seconds"] > 15.0 and row["realtime_factor"] > 0.0
    split = row["split_us"]
    assert set(split) == SPLIT_KEYS | {"simulator_cpu_us", "autopilot_cpu_us"}
    parts = sum(v for k, v in split.items() if k not in ("wall_us", "simulator_cpu_us", "autopilot_cpu_us"))
    assert math.isclose(parts, split["wall_us"], rel_tol=1e-6), split
    assert 0.0 < split["simulator_cpu_us"] <= split["wall_us"] * 1.05  # CPU time of this process, not of PX4
    # PX4's CPU time per exchange (its threads, from /proc): it does work every exchange, so it is positive, and it
    # is at most what all the cores could give it in the wall time of an exchange
    cores = len(os.sched_getaffinity(0))
    assert 0.0 < split["autopilot_cpu_us"] <= split["wall_us"] * cores * 1.05, split
    # the ceiling it sets is above the speed reached (the run paid for the simulator too)
    assert row["autopilot_ceiling_realtime_factor"] > row["realtime_factor"], row


def test_bench_busy_row_shape():
    """A --busy row (rigid, short, two pairs): the lockstep beside one CPU-bound process, against a quiet run of the
    case before each; the medians of what the pairs measured; and a quiet run on one core, after which this process
    may use all its cores again."""
    from xsf_sitl.commands.bench import bench_busy
    from xsf_sitl.vehicle import default_vehicle_path, load_vehicle

    cores = os.sched_getaffinity(0)
    row = bench_busy(load_vehicle(default_vehicle_path()), "rigid", "udp", 1.0, pairs=2)
    assert set(row) == {"model", "transport", "pairs", "realtime_factor", "quiet_realtime_factor", "busy_over_quiet",
                        "split_us", "one_core_realtime_factor"}
    assert row["pairs"] == 2 and row["realtime_factor"] > 0.0 and row["quiet_realtime_factor"] > 0.0
    assert row["one_core_realtime_factor"] > 0.0
    assert 0.0 < row["busy_over_quiet"] < 10.0  # a ratio of two real-time factors of the same case
    assert set(row["split_us"]) == SPLIT_KEYS
    assert os.sched_getaffinity(0) == cores


def test_one_core_run_gives_the_cores_back_when_it_fails(monkeypatch):
    """A one-core lockstep run that raises still leaves this thread all the cores it had."""
    from xsf_sitl.commands import bench

    def fail(*args):
        assert len(os.sched_getaffinity(0)) == 1  # the run itself sees one core
        raise RuntimeError("the benchmark's autopilot did not bind")

    cores = os.sched_getaffinity(0)
    monkeypatch.setattr(bench, "_lockstep", fail)
    with pytest.raises(RuntimeError, match="did not bind"):
        bench.bench_lockstep(None, "rigid", "udp", 1.0, one_core=True)
    assert os.sched_getaffinity(0) == cores
