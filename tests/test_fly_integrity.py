"""``fly`` says "completed" only of its own mission, flown to the end (issue 13): a second, real pymavlink ground
station on the firmware's telemetry stream changes the mode or uploads another mission during a rigid hover
flight, and the summary says so; a SIGTERM during the flight ends ``fly`` within seconds, with a summary that
does not call a vehicle in the air landed."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from xsf_sitl.commands.fly import fly_mission
from xsf_sitl.commands.outcome import Outcome
from xsf_sitl.vehicle import default_vehicle_path, load_vehicle
from xsf_sitl.wire.ground_station import GroundStation
from xsf_sitl.wire.mavlink import PX4_CUSTOM_MAIN_MODE_AUTO, PX4_CUSTOM_SUB_MODE_AUTO_LAND, mavlink
from xsf_sitl.wire.mission_file import find_mission, load_mission

pytestmark = pytest.mark.slow
HOVER = find_mission("hover")
OTHER_SYSTEM_ID = 254  # the second ground station's id (fly's station is 255)
STATION_S = 120.0  # wall time the second station waits for the flight to reach the loiter (a loaded machine)


def _fly_with_intruder(act) -> tuple:
    """Fly the rigid hover mission with a second ground station on a telemetry output of the firmware; once the
    vehicle loiters (MISSION_CURRENT 1), ``act(station)`` runs."""
    intruder = GroundStation("udpin:127.0.0.1:0", system_id=OTHER_SYSTEM_ID)
    port = intruder.conn.port.getsockname()[1]
    acted = threading.Event()

    def station() -> None:
        try:
            intruder.wait_for_autopilot(STATION_S)
            deadline = time.monotonic() + STATION_S
            while time.monotonic() < deadline:
                msg = intruder.receive({"MISSION_CURRENT"}, 1.0)
                if msg is not None and msg.seq == 1:
                    act(intruder)
                    acted.set()
                    return
        finally:
            intruder.close()

    thread = threading.Thread(target=station, daemon=True)
    thread.start()
    summary = fly_mission(load_vehicle(default_vehicle_path()), HOVER, "rigid", 0, quiet=True,
                          gcs_outputs=[f"127.0.0.1:{port}"])
    thread.join(5.0)
    return summary, acted.is_set()


def test_a_mode_change_by_another_station_is_reported() -> None:
    # the other station commands AUTO.LAND during the loiter: the vehicle lands and disarms, but fly did not fly
    # its mission to the end (the loiter was cut short) and says why
    summary, acted = _fly_with_intruder(
        lambda gs: gs.set_px4_mode(PX4_CUSTOM_MAIN_MODE_AUTO, PX4_CUSTOM_SUB_MODE_AUTO_LAND))
    assert acted, "the second station never saw the loiter"
    assert summary.outcome is Outcome.MISSION_NOT_COMPLETED, summary.text()
    assert "mode changed to AUTO.LAND, not by fly" in summary.reason
    assert "NOT completed" in summary.text()


def test_a_mission_uploaded_by_another_station_is_reported() -> None:
    # the other station uploads its own hover (same item count): the firmware restarts at item 0, which fly sees
    # as MISSION_CURRENT going back; the vehicle flies the other mission, lands and disarms: not fly's completion
    summary, acted = _fly_with_intruder(
        lambda gs: gs.upload_mission(load_mission(HOVER), timeout_s=10.0, verify=False, log=lambda line: None))
    assert acted, "the second station never saw the loiter"
    assert summary.outcome is Outcome.MISSION_NOT_COMPLETED, summary.text()
    assert "mission restarted: current item went from 1 to 0, not by fly" in summary.reason


def test_fly_alone_completes_with_every_item_reached() -> None:
    # the reference for the two above: the same flight with nobody else on the link completes
    summary = fly_mission(load_vehicle(default_vehicle_path()), HOVER, "rigid", 0, quiet=True)
    assert summary.outcome is Outcome.DONE, summary.text()
    assert summary.landed and "landed at NED" in summary.text()


def test_sigterm_in_the_air_ends_fly_quickly_and_says_in_the_air(tmp_path: Path) -> None:
    # SIGTERM once the vehicle is above 1 m (the progress line shows it): exit 130 within 5 s (the mission thread
    # and the firmware stop at once), and the summary places the vehicle in the air, not "landed"
    proc = subprocess.Popen([sys.executable, "-m", "xsf_sitl", "fly", "hover", "--model", "rigid"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=_env(), cwd=tmp_path)
    try:
        seen = b""
        deadline = time.monotonic() + 180.0
        while time.monotonic() < deadline:  # the progress line: "... altitude   1.23 m "
            chunk = os.read(proc.stderr.fileno(), 4096)
            if not chunk:
                break
            seen += chunk
            lines = seen.replace(b"\r", b"\n").split(b"\n")
            heights = [float(line.split(b"altitude")[1].split()[0]) for line in lines[:-1] if b"altitude" in line]
            if heights and heights[-1] > 1.0:
                break
        else:
            pytest.fail("the vehicle never climbed above 1 m")
        assert proc.poll() is None, seen.decode(errors="replace")
        sent = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30.0)
        elapsed = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    text = out.decode()
    assert proc.returncode == 130, text + err.decode()
    assert elapsed < 5.0, f"fly took {elapsed:.1f} s to exit after SIGTERM"
    assert "NOT completed (interrupted" in text, text
    assert "landed at" not in text and "(in the air, " in text, text


def _env() -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(Path(__file__).parents[1]),
                                                                   os.environ.get("PYTHONPATH")])))


def _fly(tmp_path: Path, name: str, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "xsf_sitl", "fly", "hover", "--model", "rigid", "--quiet",
                             "--csv", str(tmp_path / f"{name}.csv"), *extra], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, env=_env(), cwd=tmp_path)


def test_instances_fly_side_by_side(tmp_path: Path) -> None:
    # two fly runs (instances 1 and 2) and a serve --autopilot builtin --instance 3 at once: a pymavlink client on
    # instance 3's MAVSDK port (14543) hears exactly one system, id 4, and flies hover on it; every flight
    # completes, and each fly's CSV is byte for byte that of a lone run of the same seed (instance 0)
    lone = _fly(tmp_path, "lone")
    assert lone.wait(300.0) == 0, lone.stdout.read().decode()
    serve = subprocess.Popen([sys.executable, "-m", "xsf_sitl", "serve", "--model", "rigid", "--autopilot",
                              "builtin", "--instance", "3", "--speed", "0"], stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, env=_env(), cwd=tmp_path)
    flies = [_fly(tmp_path, f"i{n}", "--instance", str(n)) for n in (1, 2)]
    try:
        with GroundStation("udpin:127.0.0.1:14543") as client:
            systems: set[int] = set()
            deadline = time.monotonic() + 120.0
            while time.monotonic() < deadline and not systems:  # the first heartbeats (serve starts the firmware)
                hb = client.receive({"HEARTBEAT"}, 1.0)
                if hb is not None and hb.type != mavlink.MAV_TYPE_GCS:
                    systems.add(hb.get_srcSystem())
            listen_until = time.monotonic() + 3.0  # then 3 s more: a second system would have shown by then
            while time.monotonic() < listen_until:
                hb = client.receive({"HEARTBEAT"}, 0.5)
                if hb is not None and hb.type != mavlink.MAV_TYPE_GCS:
                    systems.add(hb.get_srcSystem())
            assert systems == {4}
            result = client.upload_mission(load_mission(HOVER), timeout_s=30.0, arm_and_start=True, target_system=4,
                                           log=lambda line: None)
            current: list[int] = []  # MISSION_CURRENT seqs: past item 0 (the take-off), the vehicle has flown
            watched = client.watch(flown=lambda: bool(current) and max(current) >= 1, on_current=current.append,
                                   wall_limit_s=240.0)
        assert result.system_id == 4
        assert watched.end.value == "landed and disarmed" and watched.items_reached == [0, 1, 2]
        outputs = [p.communicate(timeout=300.0)[0].decode() for p in flies]
        for p, text in zip(flies, outputs):
            assert p.returncode == 0 and "mission hover: completed" in text, text
    finally:
        for p in [serve, *flies]:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        serve.wait(30.0)
        for p in flies:
            p.wait(30.0)
    lone_csv = (tmp_path / "lone.csv").read_bytes()
    assert (tmp_path / "i1.csv").read_bytes() == lone_csv
    assert (tmp_path / "i2.csv").read_bytes() == lone_csv
