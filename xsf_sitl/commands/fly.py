"""``xsf-sitl fly MISSION``: the main job.  Simulator + built-in firmware, the mission uploaded over MAVLink to the
firmware's ground-station port, armed, flown to the end, landed, and a summary.

Processes and links (the same as with PX4: nothing in-process short-cuts the protocol):

    this process: simulator (SitlVehicle) --UDP HIL--> firmware process (python -m firmware_bridge.firmware)
    this process: mission uploader / monitor --UDP MAVLink--> firmware's ground-station port

``serve --autopilot builtin`` runs the same without a mission until stopped, so a user can connect QGroundControl,
MAVProxy or a MAVSDK script (the firmware streams to UDP 14550 and 14540 on 127.0.0.1 and answers whoever writes).
"""

from __future__ import annotations

import math
import os
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from ..wire.geodesy import DEFAULT_HOME, Home, geodetic_to_ned
from ..sitl.sensors import SensorSuite
from ..dynamics.simulation import Simulation, State
from ..sitl.endpoint import SitlConfig, SitlVehicle
from ..recording.trajectory import TrajectoryWriter
from ..vehicle import Vehicle

MISSION_TIMEOUT_S = 600.0  # simulated seconds after which an unfinished mission is abandoned
START_AT_S = 5.0  # simulated time at which the simulation holds while the mission is armed and started


class StartGate:
    """Makes ``fly`` deterministic: the simulation holds at ``START_AT_S`` (an observer that blocks) until the
    mission has been uploaded, armed and started over MAVLink, so the commands take effect at the same simulated
    instant in every run, whatever the wall-clock timing of the link.  The firmware keeps serving its
    ground-station port while the simulator holds (firmware.IDLE_POLL_S)."""

    def __init__(self, at_s: float) -> None:
        self.at_s = at_s
        self.holding = threading.Event()
        self.released = threading.Event()

    def observe(self, s: State) -> None:
        if s.time_s + 1e-9 >= self.at_s and not self.released.is_set():
            self.holding.set()
            self.released.wait(120.0)
            self.released.set()

    def release(self) -> None:
        self.released.set()


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    s = socket.socket(socket.AF_INET, kind)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@dataclass
class FlightLog:
    """What the summary needs, gathered from the true states (observer of the simulation: reads only)."""

    path_ned: np.ndarray | None = None  # planned path (mission legs), NED from home
    start_ned: np.ndarray = field(default_factory=lambda: np.zeros(3))
    takeoff_s: float | None = None
    landing_s: float | None = None
    max_altitude_m: float = 0.0
    max_arm_m: float = 0.0
    max_blade_m: float = 0.0
    errors: list[float] = field(default_factory=list)
    last: State | None = None

    def observe(self, s: State) -> None:
        self.last = s
        rel = s.position_ned_m - self.start_ned
        altitude = -float(rel[2])
        self.max_altitude_m = max(self.max_altitude_m, altitude)
        self.max_arm_m = max(self.max_arm_m, float(np.abs(s.arm_tip_deflection_m).max()))
        self.max_blade_m = max(self.max_blade_m, float(np.abs(s.blade_tip_deflection_m).max()))
        airborne = altitude > 0.2
        if airborne and self.takeoff_s is None:
            self.takeoff_s = s.time_s
        if self.takeoff_s is not None and not airborne and s.time_s - self.takeoff_s > 2.0:
            self.landing_s = self.landing_s or s.time_s
        elif airborne:
            self.landing_s = None
        if airborne and self.path_ned is not None and altitude > 1.0:
            self.errors.append(_distance_to_path(rel, self.path_ned))


def _distance_to_path(p: np.ndarray, path: np.ndarray) -> float:
    """Distance from p to the polyline through ``path`` (N x 3)."""
    best = math.inf
    for a, b in zip(path[:-1], path[1:]):
        ab = b - a
        t = 0.0 if not ab.any() else float(np.clip((p - a) @ ab / (ab @ ab), 0.0, 1.0))
        best = min(best, float(np.linalg.norm(p - (a + t * ab))))
    return best


def mission_path(mission, home: Home) -> np.ndarray:
    """The planned path: home, then every positioned item (take-off straight up), NED from home."""
    points = [np.zeros(3)]
    for item in mission.items_for_upload():
        if item.command in (16, 19, 21, 22) and item.frame in (3, 6):
            if item.command == 22 or not (math.isfinite(item.x) and item.x != 0.0):
                ned = points[-1].copy()
            else:
                ned = geodetic_to_ned(item.x, item.y, home.altitude_m, home)
            ned[2] = -item.z if item.command != 21 else 0.0
            points.append(ned)
    return np.array(points)


class Progress:
    """One status line, rewritten at most twice a second (wall time)."""

    def __init__(self, quiet: bool, wall0: float) -> None:
        self.quiet = quiet
        self.wall0 = wall0
        self.next = 0.0
        self.item = "-"

    def observe(self, s: State) -> None:
        now = time.monotonic()
        if self.quiet or now < self.next:
            return
        self.next = now + 0.5
        rtf = s.time_s / max(now - self.wall0, 1e-9)
        sys.stderr.write(f"\r t={s.time_s:7.2f} s  x{rtf:5.2f} real time  item {self.item:>3}  "
                         f"altitude {-s.position_ned_m[2] - 0.149:6.2f} m ")
        sys.stderr.flush()

    def done(self) -> None:
        if not self.quiet:
            sys.stderr.write("\n")


def start_firmware(vehicle_path: str, hil: str, gcs_port: int, ground_truth: bool = False,
                   output=subprocess.DEVNULL, gcs_outputs: Sequence[str] = ()) -> subprocess.Popen:
    """The built-in firmware as its own process (it uses the second core; the GIL is not shared).

    ``hil``: "udp:HOST:PORT" (the firmware binds it) or "tcp:HOST:PORT" (it connects); ``output``: where its log
    lines go (None: this process's terminal); ``gcs_outputs``: its --gcs-output values (HOST:PORT or "none"; empty:
    its defaults, UDP 14550 and 14540).
    """
    cmd = [sys.executable, "-m", "firmware_bridge.firmware", "--vehicle", vehicle_path, "--hil", hil,
           "--gcs-port", str(gcs_port)]
    for address in gcs_outputs:
        cmd += ["--gcs-output", address]
    if ground_truth:
        cmd += ["--param", "EST_GROUND_TRUTH=1"]
    return subprocess.Popen(cmd, stdout=output, stderr=subprocess.STDOUT if output is not None else None,
                            env={**os.environ, "MAVLINK20": "1"})


INTERRUPTED = "interrupted (SIGINT/SIGTERM)"


@dataclass(frozen=True)
class FlySummary:
    mission: str
    model: str
    seed: int
    completed: bool
    reason: str
    sim_time_s: float
    wall_time_s: float
    flight_time_s: float | None
    tracking_rms_m: float | None
    tracking_max_m: float | None
    max_altitude_m: float
    max_arm_deflection_m: float
    max_blade_deflection_m: float
    final_position_ned_m: tuple[float, float, float]

    def text(self) -> str:
        def opt(v, fmt):
            return "n/a" if v is None else format(v, fmt)

        n, e, d = self.final_position_ned_m
        return "\n".join([
            f"mission {self.mission}: {'completed' if self.completed else 'NOT completed'} ({self.reason})",
            f"  model {self.model}, seed {self.seed}; {self.sim_time_s:.1f} s simulated in {self.wall_time_s:.1f} s "
            f"({self.sim_time_s / max(self.wall_time_s, 1e-9):.2f} x real time)",
            f"  flight time {opt(self.flight_time_s, '.1f')} s, max altitude {self.max_altitude_m:.2f} m, "
            f"path tracking error rms {opt(self.tracking_rms_m, '.2f')} m, max {opt(self.tracking_max_m, '.2f')} m",
            f"  max arm tip deflection {1e3 * self.max_arm_deflection_m:.1f} mm, "
            f"max blade tip deflection {1e3 * self.max_blade_deflection_m:.1f} mm",
            f"  landed at NED {n:.2f}, {e:.2f}, {d:.2f} m from the start",
        ])


def fly_mission(vehicle: Vehicle, mission_path_file: str | Path, model: str = "flexible", seed: int = 0,
                speed: float = 0.0, csv_path: str | None = None, record: dict | None = None, quiet: bool = False,
                ground_truth: bool = False, log: Callable[[str], None] | None = None,
                trajectory_observers: Sequence[Callable[[State], None]] = (),
                gcs_outputs: Sequence[str] = ()) -> FlySummary:
    """Fly one mission file end to end; see the module docstring.

    ``trajectory_observers`` are called with the same true states as the CSV rows (every exchange, up to 0.5 s
    after touch-down: the same states in every run of a seed); ``compare`` collects its data with one.
    ``gcs_outputs``: where the firmware streams telemetry (``start_firmware``)."""
    from firmware_bridge.mission_file import load_mission
    from firmware_bridge.uploader import upload_mission

    log = log or (lambda line: print(line, file=sys.stderr, flush=True))
    mission = load_mission(mission_path_file)
    sim = Simulation(vehicle, model)
    sensors = SensorSuite(vehicle, DEFAULT_HOME, seed=seed)
    hil_port, gcs_port = free_port(), free_port()
    firmware = start_firmware(vehicle.source, f"udp:127.0.0.1:{hil_port}", gcs_port, ground_truth=ground_truth,
                              gcs_outputs=gcs_outputs)
    flight = FlightLog(start_ned=sim.state.position_ned_m.copy())
    flight.path_ned = mission_path(mission, DEFAULT_HOME)
    wall0 = time.monotonic()
    progress = Progress(quiet, wall0)
    writer = TrajectoryWriter(csv_path) if csv_path else None
    gate = StartGate(START_AT_S)
    observers = [gate.observe, flight.observe, progress.observe]
    trajectory = ([writer.write] if writer else []) + list(trajectory_observers)
    if trajectory:
        def write(s: State) -> None:  # the trajectory ends 0.5 s after touch-down (before the firmware disarms, 1 s
            # after it detects the landing): the same rows in every run
            if flight.landing_s is None or s.time_s <= flight.landing_s + 0.5:
                for observe in trajectory:
                    observe(s)

        observers.append(write)
    recorder = None
    if record is not None:
        from ..recording.recorder import Recorder

        recorder = Recorder(sim, **record)
        observers.append(recorder.log_state)
        recorder.log_waypoints(flight.path_ned + flight.start_ned)
    _wait_until_bound(hil_port, firmware)
    config = SitlConfig(transport="udp", port=hil_port, speed=speed, autopilot_timeout_s=30.0, free_run=False)
    endpoint = SitlVehicle(sim, sensors, config, log=log if not quiet else (lambda line: None), observers=tuple(observers))
    outcome = {"completed": False, "reason": "stopped"}

    def mission_thread() -> None:
        try:
            upload_mission(f"udpout:127.0.0.1:{gcs_port}", mission, timeout_s=60.0, verify=True, log=lambda line: None)
            gate.holding.wait(120.0)
            _arm_and_start(gcs_port)
            gate.release()
            outcome["reason"] = _watch(gcs_port, endpoint, flight, progress)
            outcome["completed"] = outcome["reason"] == "landed and disarmed"
        except Exception as exc:  # reported in the summary
            outcome["reason"] = f"{type(exc).__name__}: {exc}"
        finally:
            gate.release()
            endpoint.stop()

    watcher = threading.Thread(target=mission_thread, daemon=True)
    watcher.start()
    interrupted = False
    try:
        endpoint.run()
    except KeyboardInterrupt:  # Ctrl-C, or SIGTERM made one (cli): files closed below, a summary of what flew
        interrupted = True
    finally:
        endpoint.stop()
        watcher.join(10.0)
        progress.done()
        firmware.terminate()
        try:
            firmware.wait(5.0)
        except subprocess.TimeoutExpired:
            firmware.kill()
        if writer:
            writer.close()
        if recorder is not None:
            recorder.close()
    if interrupted:
        outcome["completed"], outcome["reason"] = False, INTERRUPTED
    last = flight.last or sim.state
    rms = float(np.sqrt(np.mean(np.square(flight.errors)))) if flight.errors else None
    flight_time = None
    if flight.takeoff_s is not None:
        flight_time = (flight.landing_s or last.time_s) - flight.takeoff_s
    final = last.position_ned_m - flight.start_ned
    return FlySummary(
        mission=Path(mission_path_file).stem,
        model=model,
        seed=seed,
        completed=outcome["completed"],
        reason=outcome["reason"],
        sim_time_s=last.time_s,
        wall_time_s=time.monotonic() - wall0,
        flight_time_s=flight_time,
        tracking_rms_m=rms,
        tracking_max_m=max(flight.errors) if flight.errors else None,
        max_altitude_m=flight.max_altitude_m,
        max_arm_deflection_m=flight.max_arm_m,
        max_blade_deflection_m=flight.max_blade_m,
        final_position_ned_m=tuple(float(v) for v in final),
    )


def _wait_until_bound(port: int, firmware: subprocess.Popen, timeout_s: float = 60.0) -> None:
    """Wait until the firmware has bound its HIL port (it is then started and ready), so that the lockstep begins
    with the first sensor message and no datagram is lost: part of what makes ``fly`` deterministic."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if firmware.poll() is not None:
            raise RuntimeError(f"the built-in firmware exited at start (code {firmware.returncode})")
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            probe.bind(("127.0.0.1", port))
        except OSError:
            return  # taken: the firmware is listening
        finally:
            probe.close()
        time.sleep(0.05)
    raise RuntimeError("the built-in firmware did not start within a minute")


def _arm_and_start(gcs_port: int) -> None:
    """ARM (400) then DO_SET_MODE AUTO.MISSION (176: 1, 4, 4), each until its COMMAND_ACK says ACCEPTED.

    Sent while the simulation holds: the firmware answers commands at once, but sends no heartbeat stream then
    (its streams run on simulated time), so this does not wait for one as the uploader does."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    link = mavutil.mavlink_connection(f"udpout:127.0.0.1:{gcs_port}", source_system=255, source_component=190)
    try:
        for command, params in ((400, (1, 0, 0, 0, 0, 0, 0)), (176, (1, 4, 4, 0, 0, 0, 0))):
            for _ in range(20):
                link.mav.command_long_send(1, 1, command, 0, *params)
                ack = link.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
                if ack is not None and ack.command == command:
                    if ack.result != 0:
                        raise RuntimeError(f"the firmware refused command {command}: MAV_RESULT {ack.result}")
                    break
            else:
                raise RuntimeError(f"no COMMAND_ACK for command {command}")
    finally:
        link.close()


def _watch(gcs_port: int, endpoint: SitlVehicle, flight: FlightLog, progress: Progress) -> str:
    """Follow the flight over MAVLink until the vehicle has flown and is disarmed on the ground."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    link = mavutil.mavlink_connection(f"udpout:127.0.0.1:{gcs_port}", source_system=255, source_component=190)
    try:
        armed_seen = False
        deadline_wall = time.monotonic() + 3600.0
        link.mav.heartbeat_send(6, 8, 0, 0, 0)  # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID: the link-loss failsafe sees us
        next_beat = time.monotonic() + 1.0
        while time.monotonic() < deadline_wall:
            if endpoint.sim.time_s > MISSION_TIMEOUT_S:
                return f"mission not finished after {MISSION_TIMEOUT_S:.0f} s simulated"
            if time.monotonic() > next_beat:
                link.mav.heartbeat_send(6, 8, 0, 0, 0)
                next_beat = time.monotonic() + 1.0
            msg = link.recv_match(type=["HEARTBEAT", "MISSION_CURRENT", "STATUSTEXT"], blocking=True, timeout=0.5)
            if msg is None:
                continue
            kind = msg.get_type()
            if kind == "MISSION_CURRENT":
                progress.item = str(msg.seq)
            elif kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
                armed = bool(msg.base_mode & 128)
                armed_seen |= armed
                if armed_seen and not armed and flight.takeoff_s is not None:
                    return "landed and disarmed"
        return "wall-clock limit reached"
    finally:
        link.close()
