"""Faults, over real sockets and processes: the autopilot going away mid-flight, the ground station falling silent,
SIGINT/SIGTERM, numerical divergence, and bad input files.

``xsf-sitl serve`` runs as a subprocess (``python -m xsf_sitl``) with a recording, flown by the PX4-like test
autopilot (tests/px4_autopilot.py) from this process; the built-in firmware by tests/firmware_rig.py.  A recording
is checked with ``rerun rrd verify`` and read back.  The rigid model except where the flexible one is the point.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import signal
import struct
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from xsf_sitl.dynamics.simulation import Simulation, SimulationError
from xsf_sitl.vehicle import default_vehicle_path, load_vehicle
from xsf_sitl.wire.hil import EXCHANGE_PERIOD_S

from xsf_sitl.commands.outcome import Outcome, exit_code
from xsf_sitl.sitl.rig import FirmwareProcess
from xsf_sitl.wire.mavlink import (
    PX4_CUSTOM_MAIN_MODE_AUTO,
    PX4_CUSTOM_SUB_MODE_AUTO_LAND,
    PX4_CUSTOM_SUB_MODE_AUTO_LOITER,
    PX4_CUSTOM_SUB_MODE_AUTO_RTL,
    px4_custom_mode,
)

from .firmware_rig import (
    ANSWER_S,
    ROOT,
    FirmwareRig,
    command,
    drain,
    mavlink,
    station,
    wait,
)
from .helpers import until
from .px4_autopilot import Px4LikeAutopilot
from .rrd import column, read_rrd, verify

SERVE_START_S = 60.0  # serve's start-up (imports, tables, the recorder): seconds here, a minute on a loaded machine
FIRST_FRAME_S = 30.0  # the autopilot's patience: serve's first frame waits for its first state to be recorded
VEHICLE = load_vehicle(default_vehicle_path())
HOVER = VEHICLE.rotor.hover_speed_rad_s / VEHICLE.rotor.max_speed_rad_s
AUTO_LOITER, AUTO_RTL, AUTO_LAND = (px4_custom_mode(PX4_CUSTOM_MAIN_MODE_AUTO, sub) for sub in (
    PX4_CUSTOM_SUB_MODE_AUTO_LOITER, PX4_CUSTOM_SUB_MODE_AUTO_RTL, PX4_CUSTOM_SUB_MODE_AUTO_LAND))


class Serve:
    """``xsf-sitl serve --transport tcp --port 0 --speed 0 --record FILE ...`` as a subprocess; ``port`` is read
    from its "waiting for the autopilot" line.  ``lines`` collects its output."""

    def __init__(self, record: Path, *args: str) -> None:
        cmd = [sys.executable, "-u", "-m", "xsf_sitl", "serve", "--transport", "tcp", "--port", "0",
               "--speed", "0", "--record", str(record), *args]
        self.proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                     stdin=subprocess.DEVNULL, start_new_session=True)
        self.lines: list[str] = []
        line = self.wait_for("sitl: waiting for the autopilot on TCP", SERVE_START_S)
        self.port = int(line.rsplit(":", 1)[1])

    def wait_for(self, text: str, timeout_s: float = 30.0) -> str:
        """The next output line containing ``text`` (a blocking read: the deadline is checked between lines)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                break
            self.lines.append(line.rstrip("\n"))
            if text in line:
                return line.rstrip("\n")
        raise AssertionError(f"no {text!r} from serve; output:\n" + "\n".join(self.lines))

    def finish(self, timeout_s: float = 30.0) -> int:
        """Wait for the end; the rest of the output (read through the same buffer as ``wait_for``: communicate()
        with a time-out would read the pipe beneath it and lose what is buffered)."""
        self.proc.wait(timeout_s)  # serve writes a few lines: it cannot block on a full pipe
        self.lines += self.proc.stdout.read().splitlines()
        return self.proc.returncode

    @property
    def output(self) -> str:
        return "\n".join(self.lines)

    def kill(self) -> None:
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.communicate()


@contextlib.contextmanager
def serving(record: Path, *args: str) -> Iterator[Serve]:
    serve = Serve(record, *args)
    try:
        yield serve
    finally:
        serve.kill()


def climbing(frame) -> tuple[list[float], bool]:
    """Armed, 1.15 x hover for 1 s, then hover: airborne and still climbing slowly."""
    u = 1.15 * HOVER if frame.time_usec < 1_000_000 else HOVER
    return [u] * 4, True


def recorded_altitudes(path: Path) -> tuple[np.ndarray, np.ndarray]:
    times, values = column(read_rrd(path)["/world/series/position_m"], "Scalars:scalars")
    return np.asarray(times), -np.array([v[2] for v in values])


# ------------------------------------------------------------------------------------------------ autopilot leaves
def test_autopilot_disconnect_mid_flight_ends_cleanly_with_the_recording_flushed(tmp_path: Path) -> None:
    path = tmp_path / "flight.rrd"
    with serving(path, "--model", "rigid") as serve:
        # 2 s of frames, then it closes the connection
        pilot = Px4LikeAutopilot("tcp", serve.port, policy=climbing, max_frames=500, silence_s=FIRST_FRAME_S)
        pilot.start()
        pilot.join(60)
        assert pilot.error is None and len(pilot.frames) == 500
        line = serve.wait_for("sitl: the autopilot closed the connection at t =")
        assert serve.finish() == exit_code(Outcome.DONE), serve.output  # PX4 leaving ends serve normally
    t_closed = float(re.search(r"t = ([\d.]+) s", line).group(1))
    # 500 frames of 4 ms, and the free-run frames before the first actuator message that the autopilot skipped
    assert 2.0 <= t_closed < 2.5, t_closed
    assert "SITL ended: the autopilot closed the connection" in serve.output
    assert re.search(r"\d+ exchanges, \d+ in lockstep, 1 connection\(s\)", serve.output), serve.output
    result = verify(path)
    assert result.returncode == 0, result.stdout + result.stderr
    times, altitude = recorded_altitudes(path)
    assert times[-1] == pytest.approx(t_closed, abs=0.01)  # recorded up to the disconnect
    assert altitude[-1] > altitude[0] + 0.3  # mid-flight: it was in the air when the autopilot left


def test_a_new_autopilot_picks_up_after_a_disconnect(tmp_path: Path) -> None:
    path = tmp_path / "reconnect.rrd"
    with serving(path, "--model", "rigid", "--reconnect") as serve:
        first = Px4LikeAutopilot("tcp", serve.port, policy=climbing, max_frames=250, silence_s=FIRST_FRAME_S)
        first.start()
        first.join(60)
        assert first.error is None and len(first.frames) == 250, (first.error, len(first.frames))
        serve.wait_for("sitl: the autopilot closed the connection")
        serve.wait_for("sitl: waiting for the autopilot on TCP")  # and waits, for ever (--reconnect)
        second = Px4LikeAutopilot("tcp", serve.port, policy=climbing, max_frames=10_000, silence_s=FIRST_FRAME_S)
        second.start()
        assert second.connected.wait(20) and until(lambda: len(second.frames) > 250, 60, 0.001)
        serve.proc.send_signal(signal.SIGTERM)
        assert serve.finish() == exit_code(Outcome.INTERRUPTED), serve.output
        second.join(10)
    assert second.frames[0].time_usec > first.frames[-1].time_usec  # the simulation went on
    assert "SITL ended: stopped" in serve.output and "2 connection(s)" in serve.output
    assert verify(path).returncode == 0
    times, _ = recorded_altitudes(path)
    assert times[-1] >= second.frames[250].time_usec * 1e-6


# ------------------------------------------------------------------------------------------------ signals
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_in_lockstep_prints_the_summary_and_leaves_a_readable_recording(tmp_path: Path, sig: int) -> None:
    path = tmp_path / "signalled.rrd"
    with serving(path, "--model", "rigid") as serve:
        pilot = Px4LikeAutopilot("tcp", serve.port, policy=climbing, max_frames=None, silence_s=FIRST_FRAME_S)
        pilot.start()
        serve.wait_for("lockstep from now on")
        assert until(lambda: len(pilot.frames) > 400, 60, 0.001)
        serve.proc.send_signal(sig)
        assert serve.finish() == exit_code(Outcome.INTERRUPTED) == 130, serve.output
        pilot.join(10)
    assert not pilot.is_alive()  # the link was closed: the autopilot saw the simulator go
    assert "SITL ended: stopped" in serve.output
    summary = re.search(r"simulated ([\d.]+) s in [\d.]+ s wall .*, (\d+) exchanges, (\d+) in lockstep", serve.output)
    assert summary is not None, serve.output
    # the autopilot's frames include the free-run ones before its first answer started the lockstep (up to about
    # 125 on a loaded machine, test_autopilot_disconnect...), and the signal may cut the last exchange short
    assert int(summary.group(3)) >= 250
    result = verify(path)
    assert result.returncode == 0, result.stdout + result.stderr
    times, _ = recorded_altitudes(path)
    assert times[-1] == pytest.approx(float(summary.group(1)), abs=0.005)  # everything up to the end, one exchange


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_during_fly_prints_the_summary_and_leaves_a_readable_recording(tmp_path: Path, sig: int) -> None:
    """``fly --record`` stopped mid-flight: exit 130, the summary of what flew (with the seed), the firmware
    process gone, and a recording that ``rerun rrd verify`` accepts with everything up to the signal."""
    path = tmp_path / "fly.rrd"
    proc = subprocess.Popen([sys.executable, "-m", "xsf_sitl", "fly", "missions/urban_square.plan", "--model",
                             "rigid", "--seed", "5", "--record", str(path), "--gcs-output", "none"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT)
    try:
        # airborne: the progress line (stderr) shows an item past the take-off and some altitude
        deadline = time.monotonic() + SERVE_START_S
        seen = ""
        while time.monotonic() < deadline and not re.search(r"altitude\s+[12]\.\d\d m", seen):
            chunk = proc.stderr.read1(4096).decode()
            assert chunk, "fly ended before it flew"
            seen += chunk
        assert re.search(r"altitude\s+[12]\.\d\d m", seen), seen[-500:]
        proc.send_signal(sig)
        out_bytes, err_bytes = proc.communicate(timeout=30)
        out, err = out_bytes.decode(), err_bytes.decode()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, out + err[-2000:]
    assert "NOT completed (interrupted (SIGINT/SIGTERM))" in out and "seed 5" in out, out
    flown = float(re.search(r"([\d.]+) s simulated", out).group(1))
    assert flown > 5.0, out
    result = verify(path)
    assert result.returncode == 0, result.stdout + result.stderr
    times, _ = recorded_altitudes(path)
    # everything up to the end: the summary rounds to 0.1 s (0.05), and the signal can land between a step and
    # the observers that record it (one exchange, 4 ms)
    assert times[-1] == pytest.approx(flown, abs=0.05 + EXCHANGE_PERIOD_S + 1e-6)
    firmware = subprocess.run(["pgrep", "-f", "firmware_bridge.firmware.*--gcs-output none"], capture_output=True)
    assert firmware.returncode == 1, firmware.stdout  # no firmware process left behind


def test_signal_while_waiting_for_the_autopilot(tmp_path: Path) -> None:
    with serving(tmp_path / "empty.rrd", "--model", "rigid") as serve:
        serve.proc.send_signal(signal.SIGTERM)
        assert serve.finish(10) == exit_code(Outcome.INTERRUPTED), serve.output
    assert "SITL ended: stopped" in serve.output and "0 connection(s)" in serve.output


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_firmware_stops_on_a_signal_while_waiting_for_the_simulator(sig: int) -> None:
    # before a simulator is there the firmware blocks in its HIL connect: a signal must still end it at once
    proc = subprocess.Popen([sys.executable, "-u", "-m", "firmware_bridge.firmware", "--hil", "udp:127.0.0.1:0"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert "firmware: waiting for the simulator" in proc.stdout.readline()
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=2.0)  # its poll is 50 ms; 2 s allows for a loaded machine
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert re.search(r"firmware: ended: stopped while waiting for datagram from a simulator on UDP "
                     r"127\.0\.0\.1:\d+$", out.strip()), out


def test_firmware_stops_on_sigint_in_flight_loop() -> None:
    with FirmwareRig() as rig:
        rig.wait_ready()
        assert rig.stop(signal.SIGINT) == 0, rig.output
    assert re.search(r"^gcs: \d+ messages received .* dropped 0: none$", rig.output, re.MULTILINE), rig.output
    assert rig.output.rstrip().endswith("firmware: ended: stopped")


# ------------------------------------------------------------------------------------------------ ground station
def mode_after(conn, custom_mode: int, timeout_s: float) -> bool:
    return wait(conn, "HEARTBEAT", timeout_s, lambda m: m.get_srcComponent() == 1 and m.custom_mode == custom_mode) \
        is not None


def set_int_param(conn, name: str, value: int) -> None:
    """PARAM_SET of an INT32 parameter, byte-wise as PX4's ground stations send it."""
    conn.mav.param_set_send(1, 1, name.encode(), struct.unpack("<f", struct.pack("<i", value))[0],
                            mavlink.MAV_PARAM_TYPE_INT32)
    assert wait(conn, "PARAM_VALUE", ANSWER_S, lambda m: m.param_id == name) is not None


def test_silent_ground_station_triggers_the_link_loss_failsafe() -> None:
    # COM_DL_LOSS_T 2 s (wall clock) in the air, hovering at 1.5 m.  The station stops its heartbeats and listens:
    # with NAV_DLL_ACT 0 nothing happens; with 2 the vehicle returns to launch, with 3 it lands, each with a
    # STATUSTEXT, not before COM_DL_LOSS_T and within COM_DL_LOSS_T + 1.5 s (heartbeats every 0.2 s, the
    # firmware's 4 ms cycle, a loaded machine).  (RTL from home is short: the test takes hold back at once.)
    loss_s = 2.0
    with FirmwareRig(["--param", f"COM_DL_LOSS_T={loss_s}", "--param", "NAV_DLL_ACT=0",
                      "--param", "MIS_TAKEOFF_ALT=1.5"]) as rig:
        rig.wait_ready()
        gcs = station(f"udpout:127.0.0.1:{rig.gcs_port}")

        def beat(seconds: float) -> None:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                gcs.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                time.sleep(0.2)

        def silence(until_mode: int | None, seconds: float) -> tuple[float | None, list[str]]:
            """No heartbeats for up to ``seconds``: (wall time until the firmware's mode became ``until_mode``,
            or None, and the STATUSTEXTs seen)."""
            drain(gcs)
            start, texts = time.monotonic(), []
            while (left := start + seconds - time.monotonic()) > 0:
                msg = gcs.recv_match(type=["HEARTBEAT", "STATUSTEXT"], blocking=True, timeout=left)
                if msg is None:
                    continue
                if msg.get_type() == "STATUSTEXT":
                    texts.append(msg.text)
                elif msg.get_srcComponent() == 1 and msg.custom_mode != AUTO_LOITER:
                    return (time.monotonic() - start if msg.custom_mode == until_mode else -1.0), texts
            return None, texts

        try:
            beat(0.5)
            assert command(gcs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=ANSWER_S) == 0
            assert command(gcs, mavlink.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7, timeout=ANSWER_S) == 0
            assert mode_after(gcs, AUTO_LOITER, 30.0)  # take-off done: holding at 1.5 m
            beat(loss_s + 0.5)  # heard all along: nothing happens
            assert mode_after(gcs, AUTO_LOITER, 1.5)
            assert silence(None, loss_s + 1.5) == (None, [])  # NAV_DLL_ACT 0
            results = {}
            for action, mode in ((2, AUTO_RTL), (3, AUTO_LAND)):
                beat(0.5)
                set_int_param(gcs, "NAV_DLL_ACT", action)
                results[action] = silence(mode, loss_s + 1.5)
                assert command(gcs, mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 3, timeout=ANSWER_S) == 0  # hold
        finally:
            gcs.close()
    for action, text in ((2, "ground-station link lost: returning"), (3, "ground-station link lost: landing")):
        elapsed, texts = results[action]
        assert elapsed is not None and loss_s - 0.3 < elapsed < loss_s + 1.5, (action, elapsed)
        assert text in texts, texts


# ------------------------------------------------------------------------------------------------ divergence
SOFT_ARMS_E = 1.5e8  # 8 x softer than the paper's arm: full throttle bends it past 0.25 L in about 36 ms


def soft_vehicle(tmp_path: Path) -> Path:
    text = default_vehicle_path().read_text()
    edited = re.sub(r"(?m)^(youngs_modulus_pa\s*=\s*)1\.15e9", rf"\g<1>{SOFT_ARMS_E:g}", text, count=1)
    assert edited != text
    path = tmp_path / "soft_arms.toml"
    path.write_text(edited)
    return path


def test_divergence_stops_serve_naming_the_body_and_the_time(tmp_path: Path) -> None:
    path = tmp_path / "divergence.rrd"
    with serving(path, "--model", "flexible", "--vehicle", str(soft_vehicle(tmp_path)),
                 "--stop-outside-linear-range") as serve:
        pilot = Px4LikeAutopilot("tcp", serve.port, policy=lambda f: ([1.0] * 4, True), max_frames=1000,
                                  silence_s=FIRST_FRAME_S)
        pilot.start()
        line = serve.wait_for("sitl: simulation stopped:", 120)
        assert serve.finish() == exit_code(Outcome.SIMULATION_STOPPED) == 1, serve.output
        pilot.join(10)
    found = re.search(r"(arm\d) tip deflection ([\d.]+) m exceeds the linear-beam range \(([\d.]+) m\) at "
                      r"t = ([\d.]+) s; last good state kept \(t = ([\d.]+) s\)", line)
    assert found is not None, line
    deflection, limit, t_bad, t_good = (float(found.group(i)) for i in (2, 3, 4, 5))
    assert deflection > limit and t_bad == pytest.approx(t_good + EXCHANGE_PERIOD_S)
    assert f"sitl: last good state kept: t = {t_good:.6f} s, position NED" in serve.output
    assert "SITL ended: simulation stopped: arm" in serve.output
    # the recording is complete and ends with the last good state
    assert verify(path).returncode == 0
    times, _ = column(read_rrd(path)["/world/series/position_m"], "Scalars:scalars")
    assert times[-1] == pytest.approx(t_good, abs=1e-9)


def test_divergence_in_simulate_is_one_line_and_the_csv_ends_with_the_last_good_state(tmp_path: Path) -> None:
    csv = tmp_path / "t.csv"
    proc = subprocess.run([sys.executable, "-m", "xsf_sitl", "simulate", "--vehicle", str(soft_vehicle(tmp_path)),
                           "--throttle", "1", "--duration", "1", "--csv", str(csv), "--stop-outside-linear-range"],
                          cwd=ROOT, capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == exit_code(Outcome.SIMULATION_STOPPED) == 1, proc.stderr
    (line,) = proc.stderr.strip().splitlines()
    found = re.fullmatch(r"xsf-sitl: error: (arm\d) tip deflection [\d.]+ m exceeds the linear-beam range "
                         r"\([\d.]+ m\) at t = ([\d.]+) s; last good state kept \(t = ([\d.]+) s\)", line)
    assert found is not None, line
    rows = np.genfromtxt(csv, delimiter=",", names=True)
    assert rows["time_s"][-1] == pytest.approx(float(found.group(3)), abs=1e-9)


def test_non_finite_numerics_keep_the_last_good_state() -> None:
    # a landing gear stiff beyond anything (1e306 N/m) breaks the implicit step: the error names the time and the
    # most deflected body; the state kept is the last good one, finite, at a time before the failure
    sim = Simulation(VEHICLE.with_changes(landing_gear={"stiffness_n_m": 1e306}), "flexible")
    with pytest.raises(SimulationError) as info:
        for _ in range(10):
            sim.step([1.0] * 4, [0.0, 0.0], EXCHANGE_PERIOD_S)
    message = str(info.value)
    found = re.search(r"at t = ([\d.]+) s, most deflected before: (arm\d|blade\d[ab]) \(\d+ % of its linear-beam "
                      r"range\); last good state kept", message)
    assert found is not None, message
    state = sim.state
    assert state.time_s < float(found.group(1)) and np.all(np.isfinite(state.position_ned_m))
    assert np.all(np.isfinite(state.arm_tip_deflection_m))


# ------------------------------------------------------------------------------------------------ input files
def edited(tmp_path: Path, name: str, old: str, new: str) -> Path:
    source = ROOT / ("vehicles/xsf.toml" if name.endswith(".toml") else "missions/hover.waypoints")
    text = source.read_text()
    assert old in text
    path = tmp_path / name
    path.write_text(text.replace(old, new, 1))
    return path


def line_of(path: Path, text: str) -> int:
    return 1 + next(i for i, line in enumerate(path.read_text().splitlines()) if text in line)


# (command, file edit, what the one line must say after "FILE"); the loaders' own messages are tested in
# test_vehicle.py and test_mission_file.py: here, that every entry point gives one line, exit 2, nothing on stdout
BAD_INPUTS = [
    ("fly {mission}", ("m.waypoints", "\t22\t", "\t22.5\t"), ":{line}: field command is not an integer: '22.5'"),
    ("fly missions/hover.plan --vehicle {vehicle}", ("v.toml", "chord_m = 0.020", "chord_m = -0.02"),
     ": blade.chord_m must be positive"),
    ("serve --vehicle {vehicle}", ("v.toml", "length_m = 0.23", "length_m = 0.23 0.24"),
     ": not valid TOML: .* \\(at line {line}, column"),
    ("firmware --vehicle {vehicle}", ("v.toml", "tip_mass_kg = ", "tip_mass_kg = -"),
     ": arm.tip_mass_kg must not be negative"),
]


@pytest.mark.parametrize(("cmd", "edit", "message"), BAD_INPUTS, ids=["fly-mission-line", "fly-vehicle-field",
                                                                   "serve-toml-line", "firmware-vehicle-field"])
def test_bad_input_file_is_one_line_naming_file_and_place(tmp_path: Path, cmd: str, edit: tuple[str, str, str],
                                                          message: str) -> None:
    name, old, new = edit
    path = edited(tmp_path, name, old, new)
    args = cmd.format(mission=path, vehicle=path).split()
    program = ["-m", "firmware_bridge.firmware", "--hil", "udp:127.0.0.1:1"] if args[0] == "firmware" else \
        ["-m", "xsf_sitl", args[0]]
    proc = subprocess.run([sys.executable, *program, *args[1:]], cwd=ROOT, capture_output=True, text=True, timeout=60,
                          check=False)
    assert proc.returncode == 2 and proc.stdout == "", (proc.returncode, proc.stdout)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    expected = re.escape(f"{path}") + message.format(line=line_of(path, new))
    assert re.search(expected, lines[0]), (expected, lines[0])


# ------------------------------------------------------------------------------------------------ binding
def bound_sockets(pid: int) -> set[tuple[str, str, int]]:
    """(protocol, local IPv4 address, port) of every TCP listener and UDP socket of the process and its children,
    from /proc (Linux): the sockets' inodes in /proc/PID/fd, their addresses in /proc/PID/net/{tcp,udp}[6]."""
    pids, found = [pid], set()
    while pids:
        p = pids.pop()
        with contextlib.suppress(OSError):
            pids += [int(c) for c in Path(f"/proc/{p}/task/{p}/children").read_text().split()]
        with contextlib.suppress(OSError):
            links = [os.readlink(fd) for fd in Path(f"/proc/{p}/fd").iterdir()]
            inodes = {link[8:-1] for link in links if link.startswith("socket:[")}
            for proto in ("tcp", "udp", "tcp6", "udp6"):
                for line in Path(f"/proc/{p}/net/{proto}").read_text().splitlines()[1:]:
                    fields = line.split()
                    if fields[9] in inodes and (proto.startswith("udp") or fields[3] == "0A"):  # 0A: LISTEN
                        address, port = fields[1].split(":")
                        ip = ".".join(str(b) for b in reversed(bytes.fromhex(address))) if len(address) == 8 \
                            else address  # IPv6: left in hex, never "127.0.0.1"
                        found.add((proto, ip, int(port, 16)))
    return found


def serve_sockets(*args: str) -> tuple[set[tuple[str, str, int]], int]:
    """The sockets of ``serve --autopilot builtin --transport udp ARGS`` once its firmware is up; its gcs port (any
    free one, as serve reports it)."""
    cmd = [sys.executable, "-u", "-m", "xsf_sitl", "serve", "--autopilot", "builtin", "--transport", "udp",
           "--model", "rigid", "--gcs-port", "0", "--gcs-output", "none", *args]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            stdin=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + SERVE_START_S
        gcs_port = None
        while "ground station on UDP" not in (line := proc.stdout.readline()):
            assert line and time.monotonic() < deadline, "the firmware's ground-station endpoint never came up"
            if (found := re.search(r"built-in firmware .* listens on UDP 127\.0\.0\.1:(\d+)$", line.rstrip())):
                gcs_port = int(found.group(1))
        assert gcs_port, "serve did not report the firmware's ground-station port"
        return bound_sockets(proc.pid), gcs_port
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
        proc.communicate(timeout=30)


@pytest.mark.skipif(not Path("/proc/self/net/udp").exists(), reason="reads sockets from Linux's /proc")
def test_the_firmware_ready_line_names_the_ports_it_bound() -> None:
    # ports 0: the kernel chooses; the ready line must name the ports the process really holds (its sockets in
    # /proc), before any simulator is there
    firmware = FirmwareProcess(default_vehicle_path(), "udp:127.0.0.1:0", gcs_port=0, args=["--gcs-output", "none"],
                               cwd=ROOT)
    try:
        ready = firmware.wait_ready()
        sockets = bound_sockets(firmware.pid)
    finally:
        code = firmware.stop()
    assert ready.transport == "udp" and ready.hil_port > 0 and ready.gcs_port > 0, ready
    assert {("udp", "127.0.0.1", ready.hil_port), ("udp", "127.0.0.1", ready.gcs_port)} <= sockets, (ready, sockets)
    assert code == 0


@pytest.mark.skipif(not Path("/proc/self/net/udp").exists(), reason="reads sockets from Linux's /proc")
def test_every_server_binds_to_loopback_by_default() -> None:
    # serve --autopilot builtin: the simulator's HIL socket, the firmware's HIL and ground-station sockets (the TCP
    # listener: test_sitl.test_binds_to_loopback_by_default; the web viewer: test_recording)
    sockets, gcs_port = serve_sockets()
    assert len(sockets) == 3 and ("udp", "127.0.0.1", gcs_port) in sockets, sockets
    assert {(proto, ip) for proto, ip, _ in sockets} == {("udp", "127.0.0.1")}, sockets
    # the check sees a wider binding when asked for one
    sockets, _ = serve_sockets("--bind", "0.0.0.0")
    assert ("udp", "0.0.0.0") in {(proto, ip) for proto, ip, _ in sockets}, sockets
