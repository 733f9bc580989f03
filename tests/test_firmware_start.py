"""The firmware process's start: what it imports, and its ready line (firmware_bridge/firmware.py, "Readiness").

Real processes and real loopback sockets: the firmware is started as ``fly`` and ``serve`` start it, and the test
plays the simulator.
"""

from __future__ import annotations

import os
import re
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from xsf_sitl.wire.mavlink import mavlink

ROOT = Path(__file__).resolve().parents[1]
READY_WITHIN_S = 2.0  # the brief's bound: no compiled kernels to load, so imports and binding take well under it
READY = re.compile(r"^firmware: ready hil=(udp|tcp):([\d.]+):(\d+) gcs=([\d.]+):(\d+)$")


def start_firmware(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "firmware_bridge.firmware", "--gcs-output", "none", *args],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            stdin=subprocess.DEVNULL, env={**os.environ, "MAVLINK20": "1"})


def ready_line(process: subprocess.Popen, timeout_s: float) -> tuple[re.Match | None, float, list[str]]:
    """The ready line's match (None if it did not come within ``timeout_s``), when it came, the lines before it.

    A reader thread hands over the lines (a ``select`` on the pipe would miss lines already in the file buffer)."""
    start = time.monotonic()
    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(target=lambda: [lines.put(line) for line in process.stdout], daemon=True).start()
    before: list[str] = []
    while (remaining := start + timeout_s - time.monotonic()) > 0:
        try:
            line = lines.get(timeout=remaining)
        except queue.Empty:
            break
        match = READY.match(line.rstrip("\n"))
        if match:
            return match, time.monotonic() - start, before
        before.append(line)
    return None, time.monotonic() - start, before


def stop(process: subprocess.Popen) -> None:
    if process.poll() is None:
        process.send_signal(signal.SIGTERM)
    try:
        process.wait(timeout=10.0)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()


def test_the_firmware_imports_no_numba_and_only_the_wire_and_vehicle_of_the_simulator() -> None:
    code = ("import firmware_bridge.firmware, sys; "
            "print(' '.join(sorted(m for m in sys.modules if m.split('.')[0] in ('numba', 'xsf_sitl'))))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    modules = out.stdout.split()
    assert "numba" not in modules and not any(m.startswith("numba.") for m in modules), modules
    allowed = [m for m in modules if m in ("xsf_sitl", "xsf_sitl.vehicle") or m.split(".")[:2] == ["xsf_sitl", "wire"]]
    assert modules == allowed, sorted(set(modules) - set(allowed))


def test_ready_line_with_ephemeral_udp_ports_within_2_s() -> None:
    process = start_firmware("--hil", "udp:127.0.0.1:0", "--gcs-port", "0")
    try:
        match, after_s, before = ready_line(process, READY_WITHIN_S)
        assert match is not None, f"no ready line within {READY_WITHIN_S} s: {before}"
        transport, hil_host, hil_port, gcs_host, gcs_port = match.groups()
        assert (transport, hil_host, gcs_host) == ("udp", "127.0.0.1", "127.0.0.1")
        assert int(hil_port) != 0 and int(gcs_port) != 0
        # the ground-station port is really the firmware's: it is taken
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            try:
                probe.bind(("127.0.0.1", int(gcs_port)))
                taken = False
            except OSError:
                taken = True
            assert taken, f"nothing bound on the reported ground-station port {gcs_port}"
        finally:
            probe.close()
        # and the HIL port answers a simulator: its first datagram is answered with the autopilot's HEARTBEAT
        sim = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sim.settimeout(READY_WITHIN_S)
        try:
            encoder = mavlink.MAVLink(None, 1, 200)
            sim.sendto(encoder.heartbeat_encode(mavlink.MAV_TYPE_GENERIC, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                       .pack(encoder), ("127.0.0.1", int(hil_port)))
            answers = encoder.parse_buffer(sim.recv(65536)) or []
        finally:
            sim.close()
        assert answers and answers[0].get_type() == "HEARTBEAT" and answers[0].autopilot == mavlink.MAV_AUTOPILOT_PX4
    finally:
        stop(process)


def test_ready_line_over_tcp_names_the_simulator_it_connected_to() -> None:
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    port = server.getsockname()[1]
    process = start_firmware("--hil", f"tcp:127.0.0.1:{port}")
    try:
        server.settimeout(READY_WITHIN_S)
        conn, _ = server.accept()
        try:
            match, _, before = ready_line(process, READY_WITHIN_S)
            assert match is not None, before
            assert match.groups()[:3] == ("tcp", "127.0.0.1", str(port))
        finally:
            conn.close()
    finally:
        stop(process)
        server.close()
