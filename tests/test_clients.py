"""End to end with the real third-party clients over loopback: MAVSDK-Python 4.x and MAVProxy 1.8.x against
``xsf-sitl serve --autopilot builtin``, pymavlink reading the firmware's mission back, and the ``fly`` main job
as a subprocess (rigid and flexible model, determinism).

Every vehicle is a subprocess (``python -m xsf_sitl ...``) in its own session, stopped with SIGTERM and, if it does
not end, SIGKILL of its process group (the simulator and the firmware process it started).  ``serve --autopilot
builtin`` streams to UDP 127.0.0.1:14550 and :14540 (instance 0), ``fly`` to 14550 only, so these tests must not
run in parallel with anything else listening there.

The rigid model runs at ``--speed 0`` (as fast as lockstep allows, about 4 to 11 x real time here).  Tolerances:
positions are the firmware's estimate (MAVSDK) or the true state (CSV); GPS noise is about 0.3 m, plus landing
drift: a landing within 2 m of the mission's last point passes.  Altitude: the mission's cruise altitude is
2.55 m; the vehicle must reach it within 0.3 m.
"""

from __future__ import annotations

import asyncio
import contextlib
import importlib.util
import math
import os
import queue
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

os.environ["MAVLINK20"] = "1"
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from xsf_sitl.wire.mission_file import GLOBAL_FRAMES, MissionItem, load_mission  # noqa: E402

from .helpers import last_point_ned, ned_of  # noqa: E402

if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":  # mavutil was imported before MAVLINK20 was set
    mavutil.set_dialect(mavutil.current_dialect)
mavlink = mavutil.mavlink

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = ROOT / "missions"
URBAN_PLAN = MISSIONS / "urban_square.plan"
URBAN_WAYPOINTS = MISSIONS / "urban_square.waypoints"
HOVER_PLAN = MISSIONS / "hover.plan"
CRUISE_ALT_M = 2.55  # urban_square's altitude (missions/README.md)
ALT_TOL_M = 0.3
LANDING_TOL_M = 2.0  # GPS noise ~0.3 m + landing drift
MAVSDK_PORT = 14540  # where the firmware streams for MAVSDK (firmware_bridge/gcs.py DEFAULT_OUTPUTS)
FLIGHT_TIMEOUT_S = 240.0  # wall clock, a whole MAVSDK scenario
FLY_TIMEOUT_S = 300.0  # wall clock, one `xsf-sitl fly` (flexible urban_square: ~45 s here)

HAVE_MAVSDK = importlib.util.find_spec("mavsdk") is not None
HAVE_MAVPROXY = importlib.util.find_spec("MAVProxy") is not None
needs_mavsdk = pytest.mark.skipif(not HAVE_MAVSDK, reason='MAVSDK-Python not installed: pip install "mavsdk>=4,<5"')
needs_mavproxy = pytest.mark.skipif(
    not HAVE_MAVPROXY,
    reason='MAVProxy not installed: pip install "MAVProxy>=1.8,<2" (headless without its GUI stack: '
           'pip install pymavlink pyserial && pip install --no-deps MAVProxy)')


# ------------------------------------------------------------------------------------------------ processes
def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stop_process(proc: subprocess.Popen, grace_s: float = 10.0) -> None:
    """SIGTERM, then SIGKILL of the process group it leads (started with start_new_session=True)."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(grace_s)
        except subprocess.TimeoutExpired:
            pass
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, signal.SIGKILL)  # whatever is left of the group: the simulator, its firmware
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(5.0)


def run_bounded(cmd: list[str], timeout_s: float, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    """Run to completion, or fail the test after ``timeout_s`` (the whole process group is killed)."""
    proc = subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            stdin=subprocess.DEVNULL, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        stop_process(proc, grace_s=5.0)
        out, err = proc.communicate()
        pytest.fail(f"{' '.join(cmd)} did not finish in {timeout_s:.0f} s\nstdout:\n{out}\nstderr:\n{err[-3000:]}")
    finally:
        stop_process(proc, grace_s=1.0)  # nothing left behind (the firmware, on an error path)
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


@contextlib.contextmanager
def serve_builtin(log_path: Path, model: str = "rigid", transport: str = "udp") -> Iterator[int]:
    """``xsf-sitl serve --autopilot builtin`` at --speed 0; yields the firmware's ground-station UDP port."""
    gcs_port = free_udp_port()
    cmd = [sys.executable, "-m", "xsf_sitl", "serve", "--autopilot", "builtin", "--model", model,
           "--speed", "0", "--gcs-port", str(gcs_port), "--transport", transport]
    with open(log_path, "w") as log:
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                start_new_session=True)
    try:
        yield gcs_port
        assert proc.poll() is None, f"serve ended early:\n{log_path.read_text()}"
    finally:
        stop_process(proc)


def mavlink_link(gcs_port: int):
    return mavutil.mavlink_connection(f"udpout:127.0.0.1:{gcs_port}", source_system=255, source_component=190)


def wait_for_firmware(gcs_port: int, timeout_s: float = 60.0) -> None:
    """Until the firmware's ground-station endpoint answers (it exists once the estimator has a GPS fix)."""
    link = mavlink_link(gcs_port)
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            link.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            msg = link.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if msg is not None and msg.get_srcComponent() == 1:
                return
        pytest.fail(f"no HEARTBEAT from the firmware on UDP {gcs_port} within {timeout_s:.0f} s")
    finally:
        link.close()


def download_mission(gcs_port: int, timeout_s: float = 20.0) -> list:
    """The vehicle's mission, read with plain pymavlink: MISSION_REQUEST_LIST -> MISSION_COUNT ->
    MISSION_REQUEST_INT per item (retried) -> MISSION_ITEM_INT; then our MISSION_ACK."""
    link = mavlink_link(gcs_port)
    try:
        deadline = time.monotonic() + timeout_s
        count = None
        while count is None:
            assert time.monotonic() < deadline, "no MISSION_COUNT"
            link.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            link.mav.mission_request_list_send(1, 1, mavlink.MAV_MISSION_TYPE_MISSION)
            msg = link.recv_match(type="MISSION_COUNT", blocking=True, timeout=0.5)
            count = None if msg is None else msg.count
        items = []
        while len(items) < count:
            assert time.monotonic() < deadline, f"item {len(items)} of {count} never came"
            link.mav.mission_request_int_send(1, 1, len(items), mavlink.MAV_MISSION_TYPE_MISSION)
            msg = link.recv_match(type="MISSION_ITEM_INT", blocking=True, timeout=0.5)
            if msg is not None and msg.seq == len(items):
                items.append(msg)
        link.mav.mission_ack_send(1, 1, mavlink.MAV_MISSION_ACCEPTED, mavlink.MAV_MISSION_TYPE_MISSION)
        return items
    finally:
        link.close()


def f32(value: float) -> float:
    return float(np.float32(value))


def assert_same_item(got, want: MissionItem, index: int) -> None:
    """A MISSION_ITEM_INT (pymavlink message or MAVSDK raw item) against a file's item, as the wire carries it:
    params and z float32, x/y int32 (degrees * 1e7 in global frames; one unit of rounding allowed)."""
    where = f"item {index} ({want.command})"
    assert (got.frame, got.command, got.autocontinue) == (want.frame, want.command, want.autocontinue), where
    for name in ("param1", "param2", "param3", "param4", "z"):
        g, w = f32(getattr(got, name)), f32(getattr(want, name))
        assert g == w or (math.isnan(g) and math.isnan(w)), f"{where}: {name} {g} != {w}"
    scale = 1e7 if want.frame in GLOBAL_FRAMES else 1.0
    for name in ("x", "y"):
        assert abs(int(getattr(got, name)) - round(getattr(want, name) * scale)) <= 1, f"{where}: {name}"


# ------------------------------------------------------------------------------------------------ MAVSDK
async def _mavsdk_session(gcs_port: int, scenario, url: str | None = None) -> None:
    """Connect MAVSDK 4.x as a ground station and run ``scenario(drone)``.

    Default: ``udpout://`` to this firmware's own port (it answers whoever writes), so that another vehicle
    streaming to 14540 at the same time (a concurrent ``fly`` or ``serve``: both stream there) cannot mix in;
    the default stream to udpin 14540 has its own test (test_mavsdk_finds_the_vehicle_on_its_default_stream)."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as sdk:
        await sdk.add_any_connection(url or f"udpout://127.0.0.1:{gcs_port}")
        drone = await sdk.first_autopilot(timeout_s=60.0)
        if drone is None:
            raise RuntimeError("MAVSDK found no autopilot (a component 1 heartbeat) within 60 s")
        await scenario(drone)


class Recorder:
    """Background subscriptions to MAVSDK telemetry; every update kept with its wall time."""

    def __init__(self, telemetry) -> None:
        self.t0 = time.monotonic()
        self.samples: dict[str, list[tuple[float, object]]] = {k: [] for k in
                                                               ("armed", "in_air", "mode", "position", "text")}
        self.tasks = [asyncio.create_task(self._follow(name, gen)) for name, gen in (
            ("armed", telemetry.subscribe_armed()), ("in_air", telemetry.subscribe_in_air()),
            ("mode", telemetry.subscribe_flight_mode()), ("position", telemetry.subscribe_position()),
            ("text", telemetry.subscribe_status_text()))]

    async def _follow(self, name: str, gen) -> None:
        async for value in gen:
            self.samples[name].append((time.monotonic() - self.t0, value))

    def last(self, name: str):
        values = self.samples[name]
        return values[-1][1] if values else None

    async def until(self, name: str, predicate, timeout_s: float, what: str) -> float:
        """Wall time (since start) of the first update of ``name`` satisfying ``predicate``, from the latest one
        on; TimeoutError (not an assertion: the xfail tests expect one specific AssertionError) after ``timeout_s``."""
        start = max(len(self.samples[name]) - 1, 0)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for t, value in self.samples[name][start:]:
                if predicate(value):
                    return t
            await asyncio.sleep(0.02)
        raise TimeoutError(f"timed out ({timeout_s:.0f} s) waiting for {what}; last {name}: {self.last(name)}; "
                             f"status texts: {self.texts()}")

    def texts(self) -> list[str]:
        return [s.text for _, s in self.samples["text"]]

    def stop(self) -> None:
        for task in self.tasks:
            task.cancel()


def raw_items(mission) -> list:
    """The file's items (home line dropped, numbered from 0) as MAVSDK raw items, the first one current (MAVSDK
    rejects a mission with no current item: CURRENT_INVALID)."""
    from mavsdk.asyncio.plugins.mission_raw import MissionItem as RawItem

    items = []
    for i in mission.items_for_upload():
        scale = 1e7 if i.frame in GLOBAL_FRAMES else 1.0
        items.append(RawItem(i.seq, i.frame, i.command, int(i.seq == 0), i.autocontinue, i.param1, i.param2,
                             i.param3, i.param4, round(i.x * scale), round(i.y * scale), i.z, 0))
    return items


async def _wait_armable(telemetry, timeout_s: float = 60.0) -> None:
    async def armable():
        async for health in telemetry.subscribe_health():
            if health.is_global_position_ok and health.is_home_position_ok and health.is_armable:
                return

    await asyncio.wait_for(armable(), timeout_s)


@needs_mavsdk
def test_mavsdk_flies_the_urban_mission(tmp_path):
    """MAVSDK 4.x: connect, upload urban_square.plan raw, read it back, arm, start, follow it to the landing.

    Default parameters, the link-loss failsafe included (NAV_DLL_ACT 2, return to launch): at --speed 0 MAVSDK's
    1 Hz (wall-clock) heartbeats must keep the link alive (before the fix the firmware counted them in simulated
    time and returned to launch mid-mission; test_mavsdk_link_survives_speed_0 is the sharper check)."""
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.mission import MissionAsync
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

    mission = load_mission(URBAN_PLAN)
    target = last_point_ned(URBAN_PLAN)
    result: dict[str, object] = {}

    async def scenario(drone) -> None:
        telemetry, action = TelemetryAsync(drone), ActionAsync(drone)
        mission_plugin, raw, params = MissionAsync(drone), MissionRawAsync(drone), ParamAsync(drone)
        rec = Recorder(telemetry)
        try:
            # MAVSDK's own reader of the .plan agrees with ours
            imported = await raw.import_qgroundcontrol_mission(str(URBAN_PLAN))
            assert len(imported.mission_items) == len(mission.items)
            for k, (got, want) in enumerate(zip(imported.mission_items, mission.items_for_upload())):
                assert_same_item(got, want, k)

            await _wait_armable(telemetry)
            assert await params.get_param_int("NAV_DLL_ACT") == 2  # the default: RTL on link loss (an INT32, as PX4)
            await raw.upload_mission(raw_items(mission))
            downloaded = await raw.download_mission()
            assert len(downloaded) == len(mission.items)
            for k, (got, want) in enumerate(zip(downloaded, mission.items_for_upload())):
                assert_same_item(got, want, k)

            await action.arm()
            await rec.until("armed", lambda a: a is True, 10.0, "armed after ARM")
            result["armed_after_arming"] = await telemetry.armed()
            await mission_plugin.start_mission()
            t_start = time.monotonic() - rec.t0
            await rec.until("mode", lambda m: m == FlightMode.MISSION, 10.0, "flight mode MISSION")
            await rec.until("in_air", lambda a: a is True, 60.0, "in_air")
            t_disarmed = await rec.until("armed", lambda a: a is False, 90.0, "disarmed after the landing")
            if rec.last("in_air"):
                await rec.until("in_air", lambda a: a is False, 10.0, "in_air False after the landing")
            await asyncio.sleep(0.5)  # a few more position updates on the ground
            result.update(t_start=t_start, t_disarmed=t_disarmed, position=await telemetry.position(),
                          in_air_at_end=await telemetry.in_air(), armed_at_end=await telemetry.armed(),
                          samples={k: list(v) for k, v in rec.samples.items()})
        finally:
            rec.stop()

    with serve_builtin(tmp_path / "serve.log") as gcs_port:
        asyncio.run(asyncio.wait_for(_mavsdk_session(gcs_port, scenario), FLIGHT_TIMEOUT_S))

    samples = result["samples"]
    texts = [s.text for _, s in samples["text"]]
    assert result["armed_after_arming"] is True
    assert result["in_air_at_end"] is False and result["armed_at_end"] is False
    t0, t1 = result["t_start"], result["t_disarmed"]
    # flight mode: MISSION from the start to the landing (then HOLD, disarmed); never RTL or LAND (a failsafe)
    modes = [m for t, m in samples["mode"] if t0 <= t < t1]
    assert FlightMode.MISSION in modes
    assert set(modes) <= {FlightMode.MISSION, FlightMode.HOLD}, (modes, texts)
    # in_air: True during the mission, while the mode is MISSION
    airborne = [t for t, a in samples["in_air"] if a is True and t0 <= t < t1]
    assert airborne, "in_air never True during the mission"
    mode_at = lambda t: [m for tm, m in samples["mode"] if tm <= t][-1]  # noqa: E731
    assert all(mode_at(t) == FlightMode.MISSION for t in airborne if t < t1 - 0.3), texts
    # altitude reached, and the landing point: the mission's last point, A
    max_rel = max(p.relative_altitude_m for t, p in samples["position"] if t0 <= t <= t1)
    assert max_rel >= CRUISE_ALT_M - ALT_TOL_M, max_rel
    pos = result["position"]
    landed = ned_of(pos.latitude_deg, pos.longitude_deg)[:2]
    assert np.linalg.norm(landed - target) < LANDING_TOL_M, (landed, target, texts)
    assert abs(pos.relative_altitude_m) < 0.5, pos


@needs_mavsdk
def test_mavsdk_finds_the_vehicle_on_its_default_stream(tmp_path):
    """``add_any_connection("udpin://0.0.0.0:14540")``, nothing sent first: the firmware's default stream to
    127.0.0.1:14540 makes MAVSDK see an autopilot, with a position and a home at DEFAULT_HOME.  (Another vehicle
    streaming there at the same time would be seen too: ``serve`` cannot move the firmware's outputs yet.)"""
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    found: dict[str, object] = {}

    async def scenario(drone) -> None:
        telemetry = TelemetryAsync(drone)
        await _wait_armable(telemetry)
        found.update(system_id=await drone.get_system_id(), position=await telemetry.position(),
                     home=await telemetry.home())

    with serve_builtin(tmp_path / "serve.log") as gcs_port:
        asyncio.run(asyncio.wait_for(_mavsdk_session(gcs_port, scenario, f"udpin://0.0.0.0:{MAVSDK_PORT}"), 90.0))
    assert found["system_id"] == 1
    for p in (found["position"], found["home"]):
        assert np.linalg.norm(ned_of(p.latitude_deg, p.longitude_deg)[:2]) < 2.0, p  # GPS noise ~0.3 m


@needs_mavsdk
def test_mavsdk_link_survives_speed_0(tmp_path):
    """A connected MAVSDK must never be declared lost: take off, hold 6 s (wall), no link-loss failsafe."""
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

    seen: dict[str, list] = {}

    async def scenario(drone) -> None:
        telemetry, action, params = TelemetryAsync(drone), ActionAsync(drone), ParamAsync(drone)
        rec = Recorder(telemetry)
        try:
            await _wait_armable(telemetry)
            await params.set_param_float("COM_DL_LOSS_T", 3.0)
            await action.arm()
            await action.takeoff()
            await rec.until("in_air", lambda a: a is True, 30.0, "in_air after take-off")
            await asyncio.sleep(6.0)
            seen.update(modes=[m for _, m in rec.samples["mode"]], texts=rec.texts())
        finally:
            rec.stop()

    with serve_builtin(tmp_path / "serve.log") as gcs_port:
        asyncio.run(asyncio.wait_for(_mavsdk_session(gcs_port, scenario), 120.0))
    assert not [t for t in seen["texts"] if "link lost" in t], seen["texts"]
    assert FlightMode.RETURN_TO_LAUNCH not in seen["modes"], seen["modes"]


# ------------------------------------------------------------------------------------------------ MAVProxy
def _run_mavproxy(gcs_port: int, cmd: str, cwd: Path, done, timeout_s: float = 30.0) -> str:
    """MAVProxy headless (it never exits by itself) until ``done(output so far)`` or ``timeout_s``; its output."""
    argv = [sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpout:127.0.0.1:{gcs_port}", "--target-system=1",
            "--non-interactive", "--no-state", "--default-modules=wp,mode,arm,cmdlong", f"--cmd={cmd}"]
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    proc = subprocess.Popen(argv, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                            text=True, env=env, start_new_session=True)
    lines: queue.Queue[str | None] = queue.Queue()

    def reader() -> None:
        for line in proc.stdout:
            lines.put(line)
        lines.put(None)

    threading.Thread(target=reader, daemon=True).start()
    out: list[str] = []
    deadline = time.monotonic() + timeout_s
    try:
        while time.monotonic() < deadline:
            try:
                line = lines.get(timeout=0.2)
            except queue.Empty:
                continue
            if line is None:
                break
            out.append(line)
            if done("".join(out)):
                break
    finally:
        stop_process(proc, grace_s=5.0)
    while True:
        try:
            line = lines.get(timeout=1.0)
        except queue.Empty:
            break
        if line is None:
            break
        out.append(line)
    return "".join(out)


@needs_mavproxy
def test_mavproxy_uploads_the_urban_waypoints(tmp_path):
    """``mavproxy.py ... --cmd="wp load missions/urban_square.waypoints"`` (MAVProxy connecting out to the
    firmware's port, --target-system=1): the firmware holds the file's 12 items (it drops MAVProxy's home line,
    item 0 as written), read back with pymavlink and with MAVProxy's own ``wp list``.

    ``wp load`` and ``wp list`` are two MAVProxy runs: in one ``--cmd`` the ``wp list`` starts a download at once,
    whose MISSION_COUNT (the old mission's) clears MAVProxy's loaded list in the middle of its own upload
    ("Request for bad ... (max 0)", the firmware cancels the upload) -- MAVProxy's limitation, not the vehicle's."""
    wpl = load_mission(URBAN_WAYPOINTS)
    assert wpl.home is not None and len(wpl.items) == 12
    with serve_builtin(tmp_path / "serve.log") as gcs_port:
        wait_for_firmware(gcs_port)  # --cmd runs at once: the firmware's port must exist before MAVProxy starts
        out = _run_mavproxy(gcs_port, f"wp load {URBAN_WAYPOINTS}", tmp_path, lambda text: "MISSION_ACK" in text)
        downloaded = download_mission(gcs_port)
        listing = _run_mavproxy(gcs_port, "wp list", tmp_path, lambda text: text.count(" p1=") >= len(wpl.items))
    # MAVProxy's account of the upload: 13 lines loaded (home + 12), all 13 sent, accepted
    assert f"Loaded 13 waypoints from {URBAN_WAYPOINTS}" in out, out
    assert "Sent all 13 waypoints" in out, out
    assert "MISSION_ACK: TYPE_MISSION: ACCEPTED" in out, out
    # the vehicle's mission: the file's items after the home line
    assert len(downloaded) == len(wpl.items), [m.command for m in downloaded]
    for k, (got, want) in enumerate(zip(downloaded, wpl.items)):
        assert got.seq == k
        assert_same_item(got, want, k)
    # MAVProxy's `wp list`: "COMMAND FRAME LAT LON ALT p1=.. p2=.. p3=.. p4=.. cur=.. auto=.."
    rows = [line.split() for line in listing.splitlines() if " p1=" in line]
    assert len(rows) == len(wpl.items), listing
    for row, want in zip(rows, wpl.items):
        assert (int(row[0]), int(row[1])) == (want.command, want.frame), row
        assert abs(float(row[2]) - want.x) < 2e-7 and abs(float(row[3]) - want.y) < 2e-7, row
        assert abs(float(row[4]) - want.z) < 1e-4, row
        assert float(row[8].split("=")[1]) == pytest.approx(want.param4, abs=0.05), row


# ------------------------------------------------------------------------------------------------ fly
def fly(mission: Path, csv: Path, *args: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "xsf_sitl", "fly", str(mission), "--quiet", "--csv", str(csv), *args]
    return run_bounded(cmd, FLY_TIMEOUT_S)


def read_csv(path: Path) -> dict[str, np.ndarray]:
    data = np.genfromtxt(path, delimiter=",", names=True)
    return {name: data[name] for name in data.dtype.names}


ARM_COLUMNS = [f"arm{i}_{d}_m" for i in range(1, 5) for d in ("vertical", "lateral")]


@pytest.mark.parametrize("model", ["rigid", "flexible"])
def test_fly_urban_square(model, tmp_path):
    """``xsf-sitl fly missions/urban_square.plan --model M --quiet --csv FILE``: exit 0, completed, reaches the
    cruise altitude, lands at A; arm deflections nonzero in the flexible model only (flexible: ~45 s wall here)."""
    csv = tmp_path / f"urban_{model}.csv"
    proc = fly(URBAN_PLAN, csv, "--model", model)
    assert proc.returncode == 0, proc.stdout + proc.stderr[-3000:]
    assert "mission urban_square: completed (landed and disarmed)" in proc.stdout, proc.stdout
    # the vibration line: ArduPilot's VIBE of the IMU samples (xsf_sitl/sitl/vibration.py), well below the 30 m/s^2
    # ArduPilot calls fine on a mission flown this gently, no accelerometer clip (16 g range)
    vibe = re.search(r"vibration \(VIBE x, y, z\) max ([\d.]+), ([\d.]+), ([\d.]+) m/s\^2, mean .*; accelerometer "
                     r"clips (\d+)", proc.stdout)
    assert vibe and max(float(v) for v in vibe.groups()[:3]) < 30.0 and vibe.group(4) == "0", proc.stdout
    d = read_csv(csv)
    altitude = -(d["down_m"] - d["down_m"][0])  # height of the body above its start (on the ground)
    # cruise altitude: the median height while airborne above 2 m within ALT_TOL_M of 2.55 m; excursions (take-off
    # overshoot, the corners where the swivels brake the vehicle and the collective follows late): below 0.5 m
    cruise = altitude[altitude > 2.0]
    assert abs(np.median(cruise) - CRUISE_ALT_M) <= ALT_TOL_M, (np.median(cruise), proc.stdout)
    assert altitude.max() - CRUISE_ALT_M <= 0.5, (altitude.max(), proc.stdout)
    target = last_point_ned(URBAN_PLAN)
    landed = np.array([d["north_m"][-1] - d["north_m"][0], d["east_m"][-1] - d["east_m"][0]])
    assert np.linalg.norm(landed - target) < LANDING_TOL_M, (landed, target, proc.stdout)
    assert abs(altitude[-1]) < 0.05, altitude[-1]  # on the ground at the end
    arms = np.abs(np.column_stack([d[c] for c in ARM_COLUMNS]))
    if model == "flexible":
        assert (arms.max(axis=0) > 1e-4).all(), arms.max(axis=0)  # every arm bends (hover: ~11.5 mm up)
    else:
        assert (arms == 0.0).all()


def test_fly_streams_only_where_gcs_output_says(tmp_path):
    """``fly --gcs-output 127.0.0.1:P``: the firmware's telemetry goes to P, not to the default 14550 (where a
    user's own ground station may be listening to another vehicle)."""
    chosen = mavutil.mavlink_connection("udpin:127.0.0.1:0")
    default = mavutil.mavlink_connection("udpin:127.0.0.1:14550")
    port = chosen.port.getsockname()[1]
    got: dict[str, list] = {"chosen": [], "default": []}

    def drain(name: str, conn: mavutil.mavfile, stop: threading.Event) -> None:
        while not stop.is_set():
            msg = conn.recv_match(blocking=True, timeout=0.2)
            if msg is not None and msg.get_type() != "BAD_DATA":
                got[name].append(msg.get_type())

    stop = threading.Event()
    threads = [threading.Thread(target=drain, args=(n, c, stop), daemon=True)
               for n, c in (("chosen", chosen), ("default", default))]
    for t in threads:
        t.start()
    try:
        proc = fly(HOVER_PLAN, tmp_path / "hover.csv", "--model", "rigid", "--gcs-output", f"127.0.0.1:{port}")
    finally:
        stop.set()
        for t in threads:
            t.join(2.0)
        chosen.close()
        default.close()
    assert proc.returncode == 0, proc.stdout + proc.stderr[-3000:]
    assert got["chosen"].count("HEARTBEAT") >= 5 and "GLOBAL_POSITION_INT" in got["chosen"], got["chosen"][:20]
    assert got["default"] == [], got["default"][:20]


# ------------------------------------------------------------------------------------------------ determinism
@pytest.fixture(scope="module")
def hover_runs(tmp_path_factory) -> dict[str, Path]:
    """``fly missions/hover.plan --model rigid --csv`` with --seed 3 twice and --seed 4 once."""
    root = tmp_path_factory.mktemp("hover")
    runs = {}
    for name, seed in (("a", 3), ("b", 3), ("c", 4)):
        csv = root / f"hover_{name}.csv"
        proc = fly(HOVER_PLAN, csv, "--model", "rigid", "--seed", str(seed))
        assert proc.returncode == 0, proc.stdout + proc.stderr[-3000:]
        runs[name] = csv
    return runs


def test_fly_same_seed_gives_identical_csv(hover_runs):
    a, b = hover_runs["a"].read_bytes(), hover_runs["b"].read_bytes()
    assert a == b, f"first difference at byte {next(i for i, (x, y) in enumerate(zip(a, b)) if x != y)}"


def test_fly_different_seed_flies_the_same_mission_on_other_noise(hover_runs):
    """Another seed draws other sensor noise, so the estimate and the flight differ (by more than 1 mm: the noise
    reaches the controller), but the mission flown is the same: the hover heights agree within 0.3 m (the baro's
    noise and drift) and the landing points within 2 m (four times the GPS's 0.5 m wander, which the estimate
    follows)."""
    a, c = (np.genfromtxt(hover_runs[k], delimiter=",", names=True) for k in ("a", "c"))
    n = min(a.size, c.size)
    ned_a = np.column_stack([a["north_m"], a["east_m"], a["down_m"]])
    ned_c = np.column_stack([c["north_m"], c["east_m"], c["down_m"]])
    assert np.abs(ned_a[:n] - ned_c[:n]).max() > 1e-3
    assert abs(ned_a[:, 2].min() - ned_c[:, 2].min()) < 0.3
    assert np.linalg.norm(ned_a[-1, :2] - ned_c[-1, :2]) < 2.0
