"""How well the built-in firmware flies a mission: altitude hold, corner overshoot and path error, on the firmware's
own estimate (LOCAL_POSITION_NED against the planned path in the firmware's frame, and against its
POSITION_TARGET_LOCAL_NED set-point) and on the true state (the simulation's, against the planned path from home).

    PYTHONPATH=. python tools/tracking_check.py [--mission missions/urban_square.plan] [--model rigid]
        [--seeds 0 1 2] [--ground-truth]

Definitions (the planned path is ``fly.mission_path``: home, straight up to the take-off altitude, the waypoints,
straight down at the landing point):
- altitude error: the largest |altitude - mission altitude| from the end of the climb (the first time the
  firmware's altitude set-point is within 1 cm of the take-off item's altitude) to the start of the descent
  (the last time the set-point is still within 1 cm of it), on each flown altitude.
- corner overshoot: at each corner (a waypoint where the path turns), the furthest the position got outside the
  two lines through the corner (past the corner along the incoming leg, or to the outside of the incoming leg),
  among samples within 2 m of it.
- path rms / max: distance to the planned path while more than 1 m up (as ``fly``'s summary).
- estimator error: the estimate (moved into the true frame by the firmware's home, HOME_POSITION) minus the true
  position at the same instant, rms horizontal and vertical, over the same samples.
The firmware is asked (over MAVLink, from the listener) for its position and set-point streams at 50 Hz and for
COM_DL_LOSS_T = 300 s: the link-loss failsafe runs on the wall clock, which a loaded machine can stall.
"""

from __future__ import annotations

import argparse
import math
import os
import socket
import sys
import threading
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from firmware_bridge.gcs import POSITION_TARGET_NONE_USED  # noqa: E402
from xsf_sitl.commands.fly import FlySummary, distance_to_path, fly_mission, mission_path  # noqa: E402
from xsf_sitl.dynamics.simulation import State  # noqa: E402
from xsf_sitl.vehicle import load_vehicle, default_vehicle_path  # noqa: E402
from xsf_sitl.wire.geodesy import DEFAULT_HOME, Home, geodetic_to_ned  # noqa: E402
from xsf_sitl.wire.mission_file import load_mission  # noqa: E402

STREAM_INTERVAL_US = 20_000  # 50 Hz: LOCAL_POSITION_NED and POSITION_TARGET_LOCAL_NED asked for at this rate
CORNER_RADIUS_M = 2.0
MIN_TURN_RAD = math.radians(20.0)  # a waypoint where the path turns more than this is a corner
ALT_TOL_M = 0.01
LINK_LOSS_S = 300.0  # COM_DL_LOSS_T for the measured flights (its maximum)


class TelemetryListener:
    """Receives the firmware's streams on a UDP port given to ``fly_mission(gcs_outputs=...)``; asks the firmware
    (the sender of the first datagram) for the position and set-point streams at ``STREAM_INTERVAL_US``."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.mav = mavlink2.MAVLink(None, srcSystem=254, srcComponent=191)
        self.estimate: list[tuple[float, float, float, float]] = []  # t, n, e, d
        self.setpoint: list[tuple[float, float, float, float]] = []
        self.full: list[tuple[float, ...]] = []  # t, position, velocity, acceleration, yaw
        self.home: Home | None = None
        self.link_loss_s: float | None = None  # COM_DL_LOSS_T as the firmware echoed it
        self._firmware: tuple[str, int] | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _ask_rates(self) -> None:
        # the ground-station link-loss failsafe runs on the wall clock: on a loaded machine fly's watcher has
        # missed COM_DL_LOSS_T (10 s) of heartbeats and the vehicle returned to launch mid-mission; a measurement
        # wants the mission, so the time-out goes to its maximum
        msg = self.mav.param_set_encode(1, 1, b"COM_DL_LOSS_T", LINK_LOSS_S, mavlink2.MAV_PARAM_TYPE_REAL32)
        self.sock.sendto(msg.pack(self.mav), self._firmware)
        for msg_id in (mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink2.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED):
            msg = self.mav.command_long_encode(1, 1, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id,
                                               STREAM_INTERVAL_US, 0, 0, 0, 0, 0)
            self.sock.sendto(msg.pack(self.mav), self._firmware)

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data, address = self.sock.recvfrom(65536)
            except socket.timeout:
                continue
            except OSError:
                return
            if self._firmware is None:
                self._firmware = address
                self._ask_rates()
            try:
                messages = self.mav.parse_buffer(data) or []
            except mavlink2.MAVError:
                continue
            for msg in messages:
                kind = msg.get_type()
                if kind == "LOCAL_POSITION_NED":
                    self.estimate.append((msg.time_boot_ms * 1e-3, msg.x, msg.y, msg.z))
                elif kind == "POSITION_TARGET_LOCAL_NED" and msg.type_mask != POSITION_TARGET_NONE_USED:
                    self.setpoint.append((msg.time_boot_ms * 1e-3, msg.x, msg.y, msg.z))
                    self.full.append((msg.time_boot_ms * 1e-3, msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz,
                                      msg.afx, msg.afy, msg.afz, msg.yaw))
                elif kind == "HOME_POSITION":  # the last: with ground truth the firmware moves it to the start
                    self.home = Home(msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
                elif kind == "PARAM_VALUE" and msg.param_id == "COM_DL_LOSS_T":
                    self.link_loss_s = msg.param_value
                elif kind == "COMMAND_ACK" and msg.result != 0:
                    print(f"tracking_check: stream request refused: {msg}", file=sys.stderr)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()


def legs(path: np.ndarray) -> np.ndarray:
    """The path's points without repeats (a waypoint given twice, to turn on the spot, is one point)."""
    points = [path[0]]
    for p in path[1:]:
        if np.linalg.norm(p - points[-1]) > 1e-3:
            points.append(p)
    return np.array(points)


def leg_index(ned: np.ndarray, points: np.ndarray) -> np.ndarray:
    """For each sample (in flight order), the leg it is on: the mission progresses, so a sample moves on from leg
    k to leg k + 1 once it is nearer to that one (legs that overlap later, as a square closed over its first side,
    are told apart by the order)."""
    k, out = 0, np.zeros(len(ned), dtype=int)
    for i, p in enumerate(ned):
        while k + 2 < len(points) and distance_to_path(p, points[k + 1:k + 3]) < distance_to_path(p, points[k:k + 2]):
            k += 1
        out[i] = k
    return out


def corner_overshoot(ned: np.ndarray, points: np.ndarray) -> float:
    """The largest overshoot at a corner: how far samples on the two legs into and out of it, within
    ``CORNER_RADIUS_M`` of it, went past the corner along the incoming leg or to the outside of the incoming leg
    (for a last corner before a descent, only past it)."""
    index = leg_index(ned, points)
    worst = 0.0
    for k in range(1, len(points) - 1):
        d_in, d_out = points[k] - points[k - 1], points[k + 1] - points[k]
        if np.linalg.norm(d_in[:2]) < 0.5:
            continue  # the top of the climb
        d_in = d_in[:2] / np.linalg.norm(d_in[:2])
        vertical_out = np.linalg.norm(d_out[:2]) < 0.5
        d_out = np.zeros(2) if vertical_out else d_out[:2] / np.linalg.norm(d_out[:2])
        if not vertical_out and math.acos(float(np.clip(d_in @ d_out, -1.0, 1.0))) < MIN_TURN_RAD:
            continue
        rel = ned[:, :2] - points[k, :2]
        near = ((index == k - 1) | (index == k)) & (np.linalg.norm(rel, axis=1) < CORNER_RADIUS_M)
        if near.any():
            outside = np.maximum(rel[near] @ d_in, -(rel[near] @ d_out))
            worst = max(worst, float(outside.max()))
    return worst


@dataclass
class Figures:
    altitude_error_m: float
    overshoot_m: float
    path_rms_m: float
    path_max_m: float
    samples: int = 0

    def row(self) -> str:
        return (f"alt {self.altitude_error_m:5.3f}  overshoot {self.overshoot_m:5.3f}  rms {self.path_rms_m:5.3f}  "
                f"max {self.path_max_m:5.3f}")


def figures(t: np.ndarray, ned: np.ndarray, path: np.ndarray, altitude_m: float, window: tuple[float, float]
            ) -> Figures:
    """The figures of one flown track (times ``t``, NED positions in the frame of ``path``)."""
    hold = (t >= window[0]) & (t <= window[1])
    alt_err = float(np.max(np.abs(-ned[hold, 2] - altitude_m))) if hold.any() else math.nan
    up = -ned[:, 2] > 1.0
    errors = np.array([distance_to_path(p, path) for p in ned[up]])
    overshoot = corner_overshoot(ned, legs(path))
    return Figures(alt_err, overshoot, float(np.sqrt(np.mean(errors**2))) if errors.size else math.nan,
                   float(errors.max()) if errors.size else math.nan, int(up.sum()))


@dataclass
class Result:
    model: str
    seed: int
    ground_truth: bool
    summary: FlySummary
    estimate: Figures
    truth: Figures
    setpoint_rms_m: float  # estimate against the firmware's set-point, 3-D
    estimator_rms_m: tuple[float, float]  # (horizontal, vertical) estimate - truth
    truth_track: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 4)))
    final_roll_pitch_deg: tuple[float, float] = (math.nan, math.nan)  # the true attitude at the end


def measure(mission: str | Path, model: str = "rigid", seed: int = 0, ground_truth: bool = False,
            save: str | None = None) -> Result:
    """Fly ``mission`` once and compute the figures (module docstring); ``save``: an .npz file for the tracks."""
    vehicle = load_vehicle(default_vehicle_path())
    listener = TelemetryListener()
    truth: list[tuple[float, float, float, float]] = []
    last: list[State] = []

    def observe(s: State) -> None:
        truth.append((s.time_s, *(float(v) for v in s.position_ned_m)))
        last[:] = [s]

    try:
        summary = fly_mission(vehicle, mission, model=model, seed=seed, quiet=True, ground_truth=ground_truth,
                              trajectory_observers=[observe], gcs_outputs=[f"127.0.0.1:{listener.port}"])
    finally:
        listener.close()
    items = load_mission(mission)
    altitude = next(item.z for item in items.items_for_upload() if item.command == mavlink2.MAV_CMD_NAV_TAKEOFF)
    true_track = np.array(truth)
    true_track[:, 1:] -= true_track[0, 1:]
    est = np.array(sorted(listener.estimate))
    sp = np.array(sorted(listener.setpoint))
    if listener.home is None or len(est) == 0 or len(sp) == 0:
        raise RuntimeError("no telemetry from the firmware")
    if listener.link_loss_s != LINK_LOSS_S:
        raise RuntimeError(f"the firmware did not take COM_DL_LOSS_T={LINK_LOSS_S:g} (echoed {listener.link_loss_s})")
    at_alt = sp[np.abs(-sp[:, 3] - altitude) < ALT_TOL_M, 0]
    window = (float(at_alt[0]), float(at_alt[-1])) if at_alt.size else (math.inf, -math.inf)
    fw_path = mission_path(items, listener.home)
    # the take-off is straight up from where the firmware stood (its home: the origin)
    est_fig = figures(est[:, 0], est[:, 1:], fw_path, altitude, window)
    true_fig = figures(true_track[:, 0], true_track[:, 1:], mission_path(items, DEFAULT_HOME), altitude, window)
    sp_at_est = np.column_stack([np.interp(est[:, 0], sp[:, 0], sp[:, k]) for k in (1, 2, 3)])
    flying = (est[:, 0] >= sp[0, 0]) & (est[:, 0] <= sp[-1, 0]) & (-est[:, 3] > 1.0)
    sp_rms = float(np.sqrt(np.mean(np.sum((est[flying, 1:] - sp_at_est[flying]) ** 2, axis=1))))
    # estimator error: the estimate in the true frame (shifted by the firmware's home) against the truth
    offset = geodetic_to_ned(listener.home.latitude_deg, listener.home.longitude_deg, DEFAULT_HOME.altitude_m,
                             DEFAULT_HOME)
    true_at_est = np.column_stack([np.interp(est[:, 0], true_track[:, 0], true_track[:, k]) for k in (1, 2, 3)])
    est_true_frame = est[:, 1:].copy()
    est_true_frame[:, :2] += offset[:2]  # heights: both from where the vehicle stood
    err = est_true_frame[flying] - true_at_est[flying]
    est_rms = (float(np.sqrt(np.mean(np.sum(err[:, :2] ** 2, axis=1)))), float(np.sqrt(np.mean(err[:, 2] ** 2))))
    if save is not None:
        np.savez(save, truth=true_track, estimate=est, setpoint=sp, setpoint_full=np.array(sorted(listener.full)),
                 home=[listener.home.latitude_deg, listener.home.longitude_deg, listener.home.altitude_m],
                 window=window)
    roll, pitch, _ = last[0].euler_rad
    return Result(model, seed, ground_truth, summary, est_fig, true_fig, sp_rms, est_rms, true_track,
                  (math.degrees(roll), math.degrees(pitch)))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mission", default=str(Path(__file__).resolve().parents[1] / "missions" / "urban_square.plan"))
    p.add_argument("--model", default="rigid", choices=("rigid", "flexible"))
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--ground-truth", action="store_true")
    p.add_argument("--save", metavar="PREFIX", help="save each flight's tracks to PREFIX-MODEL-SEED.npz")
    args = p.parse_args(argv)
    for seed in args.seeds:
        save = f"{args.save}-{args.model}-{seed}{'-gt' if args.ground_truth else ''}.npz" if args.save else None
        r = measure(args.mission, args.model, seed, args.ground_truth, save)
        s = r.summary
        print(f"{r.model:8s} seed {seed} {'truth' if r.ground_truth else 'est  '} "
              f"{'landed' if s.completed else 'NOT completed: ' + s.reason}; flight {s.flight_time_s or 0:.1f} s, "
              f"wall {s.wall_time_s:.0f} s", flush=True)
        print(f"   estimate vs path: {r.estimate.row()}   vs set-point rms {r.setpoint_rms_m:5.3f}", flush=True)
        print(f"   true     vs path: {r.truth.row()}   estimator error rms h {r.estimator_rms_m[0]:5.3f} "
              f"v {r.estimator_rms_m[1]:5.3f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
