"""Hover in turbulence, flexible and rigid: what the structure and the accelerometer see.

    python tools/vibration_check.py --turbulence moderate --hold 20 [--wind N,E,D] [--seed S] [--vehicle FILE]

Flies ``missions/hover.plan`` with its loiter stretched to ``--hold`` seconds through ``fly_mission`` (the built-in
firmware, real MAVLink), once per model, and over the hold (from 2 s after the vehicle first comes within 0.2 m
of the hover height to the last time it is there) reports:

- the accelerometer vibration level as ArduPilot defines it (``xsf_sitl.sitl.vibration``: VIBE x, y, z, max and
  mean) of the true specific force at the IMU (``SensorSuite.true_specific_force``: no sensor noise), 250 Hz;
- the arm tip (vertical, lateral) and blade tip (flap, lag) deflections: rms about their mean and the frequency
  of the largest peak of their Welch spectrum (Hann, 4 s segments), over all arms / all blades.

The figures go into issue notes and the README; nothing here is a test.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np
from scipy.signal import welch

from xsf_sitl.commands.fly import fly_mission
from xsf_sitl.dynamics.simulation import State
from xsf_sitl.dynamics.wind import TURBULENCE_LEVELS, WindSpec
from xsf_sitl.sitl.sensors import SensorSuite
from xsf_sitl.sitl.vibration import VibrationMonitor
from xsf_sitl.vehicle import default_vehicle_path, find_vehicle, load_vehicle
from xsf_sitl.wire.hil import EXCHANGE_PERIOD_S
from xsf_sitl.wire.mission_file import find_mission

SETTLE_S = 2.0  # the take-off's transient is over this long after the loiter starts
SEGMENT_S = 4.0  # Welch segment: 0.25 Hz resolution
HOVER_HEIGHT_M = 1.5  # hover.plan's take-off altitude


def _hover_plan(hold_s: float, folder: Path) -> Path:
    """hover.plan with its loiter (NAV_LOITER_TIME, param 1) set to ``hold_s``."""
    plan = json.loads(find_mission("hover").read_text())
    for item in plan["mission"]["items"]:
        if item.get("command") == 19:  # MAV_CMD_NAV_LOITER_TIME
            item["params"][0] = hold_s
    path = folder / "hover_hold.plan"
    path.write_text(json.dumps(plan))
    return path


def _peak_hz(x: np.ndarray) -> float:
    f, p = welch(x - x.mean(), fs=1.0 / EXCHANGE_PERIOD_S, nperseg=int(SEGMENT_S / EXCHANGE_PERIOD_S))
    return float(f[1:][np.argmax(p[1:])])


def measure(model: str, wind: WindSpec, hold_s: float, seed: int, vehicle_file: str) -> dict:
    vehicle = load_vehicle(find_vehicle(vehicle_file))
    sensors = SensorSuite(vehicle, seed=seed)
    states: list[State] = []
    with tempfile.TemporaryDirectory() as folder:
        summary = fly_mission(vehicle, _hover_plan(hold_s, Path(folder)), model=model, seed=seed, quiet=True,
                              wind=wind, trajectory_observers=[states.append])
    if not summary.completed:
        raise RuntimeError(f"{model}: the hover did not complete: {summary.reason}")
    t = np.array([s.time_s for s in states])
    height = -np.array([s.position_ned_m[2] for s in states])
    near = np.flatnonzero(np.abs(height - height[0] - HOVER_HEIGHT_M) < 0.2)  # at the hover height
    start, end = t[near[0]] + SETTLE_S, t[near[-1]]
    hold = [s for s in states if start <= s.time_s <= end]
    monitor = VibrationMonitor()
    for s in hold:
        monitor.add(sensors.true_specific_force(s), EXCHANGE_PERIOD_S)
    vibe = monitor.report()
    arm = np.array([s.arm_tip_deflection_m for s in hold])  # (n, 4, 2) lateral, vertical
    blade = np.array([s.blade_tip_deflection_m for s in hold])  # (n, 4, 2, 2) lag, flap
    out = {"model": model, "hold_s": round(end - start, 2), "vibe_max_m_s2": vibe.max_m_s2,
           "vibe_mean_m_s2": vibe.mean_m_s2, "clips": vibe.clips}
    if np.abs(arm).max() > 0.0:
        for name, series in (("arm_vertical", arm[:, :, 1]), ("arm_lateral", arm[:, :, 0]),
                             ("blade_flap", blade[:, :, :, 1].reshape(len(hold), -1)),
                             ("blade_lag", blade[:, :, :, 0].reshape(len(hold), -1))):
            rms = float(np.sqrt(np.mean((series - series.mean(axis=0)) ** 2)))
            out[f"{name}_rms_mm"] = 1e3 * rms
            out[f"{name}_peak_hz"] = _peak_hz(series[:, 0])
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--turbulence", choices=TURBULENCE_LEVELS, default="moderate")
    p.add_argument("--wind", default="0,0,0", help="steady air velocity N,E,D m/s")
    p.add_argument("--hold", type=float, default=20.0, help="loiter seconds")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--vehicle", default=str(default_vehicle_path()))
    p.add_argument("--models", nargs="+", default=["flexible", "rigid"], choices=("flexible", "rigid"))
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    wind = WindSpec(steady_ned_m_s=tuple(float(v) for v in args.wind.split(",")), turbulence=args.turbulence)
    rows = [measure(m, wind, args.hold, args.seed, args.vehicle) for m in args.models]
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    for r in rows:
        print(f"{r['model']:8s} hold {r['hold_s']:.1f} s: VIBE max " + ", ".join(f"{v:.3f}" for v in r["vibe_max_m_s2"])
              + " mean " + ", ".join(f"{v:.3f}" for v in r["vibe_mean_m_s2"]) + f" m/s^2, clips {r['clips']}")
        for name in ("arm_vertical", "arm_lateral", "blade_flap", "blade_lag"):
            if f"{name}_rms_mm" in r:
                print(f"   {name:13s} rms {r[f'{name}_rms_mm']:.4f} mm, spectrum peak {r[f'{name}_peak_hz']:.2f} Hz")
    return 0


if __name__ == "__main__":
    sys.exit(main())
