"""Helpers shared by the tests: signal analysis for the physics tests; raw pymavlink probes (``wait``, ``command``,
``collect``) and an in-process ground-station endpoint (``Vehicle``) for the MAVLink tests, which need to see and
send exactly what is on the wire (the ground-station client itself is ``xsf_sitl.wire.ground_station``)."""

from __future__ import annotations

import contextlib
import math
import os
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from firmware_bridge.commander import Commander, Estimate, Setpoint  # noqa: E402
from firmware_bridge.gcs import GroundStationLink  # noqa: E402
from firmware_bridge.params import Params  # noqa: E402
from xsf_sitl.wire.geodesy import DEFAULT_HOME, geodetic_to_ned  # noqa: E402
from xsf_sitl.wire.mission_file import GLOBAL_FRAMES, MissionItem, load_mission  # noqa: E402

if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":  # mavutil was imported before MAVLINK20 was set
    mavutil.set_dialect(mavutil.current_dialect)


def zero_crossing_frequency(t: np.ndarray, y: np.ndarray) -> float:
    """Frequency (Hz) of a single-frequency oscillation about its mean from interpolated upward zero crossings.

    Accurate to ~1e-4 relative over tens of cycles sampled at >= 20 points per period; the signal must be
    dominated by one frequency (tests start from the corresponding mode shape).
    """
    y = np.asarray(y, dtype=float) - np.mean(y)
    idx = np.nonzero((y[:-1] < 0.0) & (y[1:] >= 0.0))[0]
    if idx.size < 3:
        raise ValueError("fewer than three zero crossings: record longer")
    crossings = t[idx] - y[idx] * (t[idx + 1] - t[idx]) / (y[idx + 1] - y[idx])
    return (idx.size - 1) / (crossings[-1] - crossings[0])


# ------------------------------------------------------------------------------------------------- MAVLink probes
def until(condition: Callable[[], bool], timeout_s: float, period_s: float = 0.01) -> bool:
    """True as soon as ``condition()`` is, False if it still is not after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(period_s)
    return True


def wait(conn: mavutil.mavfile, kind: str | list[str], timeout: float = 2.0,
         where: Callable[[Any], bool] = lambda m: True) -> Any:
    """The next ``kind`` message satisfying ``where`` within ``timeout`` seconds (others are discarded), or None."""
    deadline = time.monotonic() + timeout
    while (remaining := deadline - time.monotonic()) > 0:
        msg = conn.recv_match(type=kind, blocking=True, timeout=remaining)
        if msg is not None and where(msg):
            return msg
    return None


def collect(conn: mavutil.mavfile, seconds: float) -> list[tuple[float, Any]]:
    """Every message for ``seconds``, with its arrival time from the start."""
    start = time.monotonic()
    out: list[tuple[float, Any]] = []
    while (remaining := start + seconds - time.monotonic()) > 0:
        msg = conn.recv_match(blocking=True, timeout=remaining)
        if msg is not None and msg.get_type() != "BAD_DATA":
            out.append((time.monotonic() - start, msg))
    return out


def command(conn: mavutil.mavfile, cmd: int, *params: float, target: tuple[int, int] = (1, 1),
            timeout: float = 0.5) -> int | None:
    """COMMAND_LONG -> the result of its COMMAND_ACK (None if none came within ``timeout`` seconds)."""
    values = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(target[0], target[1], cmd, 0, *values)
    ack = wait(conn, "COMMAND_ACK", timeout, lambda m: m.command == cmd)
    return None if ack is None else ack.result


def next_of(conn: mavutil.mavfile, kind: str, timeout: float = 2.0) -> tuple[Any, list[Any]]:
    """The next ``kind`` message (None if none within ``timeout``) and the messages before it."""
    before: list[Any] = []
    deadline = time.monotonic() + timeout
    while (remaining := deadline - time.monotonic()) > 0:
        msg = conn.recv_match(blocking=True, timeout=remaining)
        if msg is None or msg.get_type() == "BAD_DATA":
            continue
        if msg.get_type() == kind:
            return msg, before
        before.append(msg)
    return None, before


def same_item(a: MissionItem, b: MissionItem, position_tolerance_deg: float = 0.0) -> bool:
    """Equal but for ``current``, lat/lon within a tolerance, floats as float32 (NaN equal to NaN)."""
    def close(u: float, v: float, tol: float = 0.0) -> bool:
        return (math.isnan(u) and math.isnan(v)) or abs(u - v) <= max(tol, 1e-6 * abs(u))
    return ((a.seq, a.frame, a.command, a.autocontinue) == (b.seq, b.frame, b.command, b.autocontinue)
            and all(close(getattr(a, f), getattr(b, f)) for f in ("param1", "param2", "param3", "param4", "z"))
            and close(a.x, b.x, position_tolerance_deg) and close(a.y, b.y, position_tolerance_deg))


# ------------------------------------------------------------------------------------------------- vehicle
class Vehicle:
    """A GroundStationLink polled every 10 ms by a thread whose commander sees the vehicle at home, landed."""

    def __init__(self, outputs: Sequence[tuple[str, int]], signing_key: bytes | None = None) -> None:
        self.params = Params()
        self.commander = Commander(self.params, DEFAULT_HOME)
        self.logs: list[str] = []
        self.link = GroundStationLink(self.commander, self.params, outputs=outputs, signing_key=signing_key,
                                      log=self.logs.append)
        self.lock = threading.Lock()  # held during each cycle: take it to touch the commander
        self.setpoint: Setpoint | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        start = time.monotonic()
        while not self._stop.is_set():
            t = time.monotonic() - start
            with self.lock:
                estimate = Estimate(t, np.zeros(3), np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3))
                self.setpoint = self.commander.update(estimate)
                self.link.poll(t)
            self._stop.wait(0.01)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.link.close()


def listener() -> mavutil.mavfile:
    """A ground station listening on an ephemeral port (``udpin:``), as system 255 component 190."""
    return mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, source_component=190)


def port_of(conn: mavutil.mavfile) -> int:
    return conn.port.getsockname()[1]


def ned_of(latitude_deg: float, longitude_deg: float) -> np.ndarray:
    return geodetic_to_ned(latitude_deg, longitude_deg, DEFAULT_HOME.altitude_m, DEFAULT_HOME)


def last_point_ned(mission_path: Path) -> np.ndarray:
    """North, east (m from DEFAULT_HOME) of the mission's last positioned item (urban_square: its NAV_LAND at A)."""
    positioned = [i for i in load_mission(mission_path).items if i.frame in GLOBAL_FRAMES and (i.x or i.y)]
    last = positioned[-1]
    return ned_of(last.x, last.y)[:2]


def stop_process_group(proc: subprocess.Popen, grace_s: float) -> None:
    """SIGTERM, then SIGKILL of the process group ``proc`` leads (started with start_new_session=True)."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(grace_s)
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, signal.SIGKILL)
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(5.0)
