"""A simulated XSF with the built-in firmware, for the tests that talk to the firmware's ground-station endpoint.

The simulator (``SitlVehicle``, rigid model by default) runs in a thread of the test process on a loopback UDP HIL
link; the firmware is its own process (``python -m firmware_bridge.firmware``), as ``xsf-sitl fly`` and ``serve
--autopilot builtin`` run it.  It streams to a listening pymavlink connection on an ephemeral port (never to the
fixed 14550/14540) and answers whoever writes to its ground-station port.  Its output is kept for the tests.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from xsf_sitl.sitl.sensors import SensorSuite  # noqa: E402
from xsf_sitl.dynamics.simulation import Simulation  # noqa: E402
from xsf_sitl.sitl.endpoint import SitlConfig, SitlSummary, SitlVehicle  # noqa: E402
from xsf_sitl.vehicle import default_vehicle_path, load_vehicle  # noqa: E402

from .helpers import command, wait  # noqa: E402

if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":  # mavutil was imported before MAVLINK20 was set
    mavutil.set_dialect(mavutil.current_dialect)
mavlink = mavutil.mavlink

ROOT = Path(__file__).resolve().parents[1]
START_TIMEOUT_S = 60.0  # firmware start-up: imports and the first GPS fix take a few seconds; 60 s on a loaded machine
GCS = (255, 190)  # the test stations' system and component
ANSWER_S = 3.0  # how long an answer that must come may take on this shared 2-core machine (returns when it comes)


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def station(url: str, key: bytes | None = None, system: int = GCS[0], component: int = GCS[1]) -> mavutil.mavfile:
    """A pymavlink ground station (``udpin:`` to listen, ``udpout:`` to write to the firmware), signing with
    ``key`` if given."""
    conn = mavutil.mavlink_connection(url, source_system=system, source_component=component)
    if key is not None:
        conn.setup_signing(key, sign_outgoing=True)
    return conn


def drain(conn: mavutil.mavfile) -> None:
    """Discard what has arrived so far."""
    while conn.recv_match(blocking=False) is not None:
        pass


def sys_status(conn: mavutil.mavfile) -> Any:
    """A SYS_STATUS sent after this request (REQUEST_MESSAGE 1): the firmware's input-error counts at that moment
    (errors_comm, errors_count1..4: firmware_bridge/gcs.py)."""
    assert command(conn, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_SYS_STATUS, timeout=ANSWER_S) == 0
    msg = wait(conn, "SYS_STATUS", ANSWER_S)
    assert msg is not None
    return msg


class FirmwareRig:
    """Simulator thread + firmware process; a context manager.  ``gcs_port``: the firmware's own UDP port;
    ``listener``: a pymavlink connection the firmware streams to.  ``stop()`` ends both and returns the
    firmware's exit code; ``output`` then holds its stdout and stderr."""

    def __init__(self, firmware_args: Sequence[str] = (), env: Mapping[str, str] | None = None, model: str = "rigid",
                 speed: float = 1.0, vehicle_path: Path | None = None, seed: int = 1) -> None:
        self.vehicle = load_vehicle(vehicle_path or default_vehicle_path())
        self.hil_port, self.gcs_port = free_port(), free_port()
        self.listener = station("udpin:127.0.0.1:0")
        listen_port = self.listener.port.getsockname()[1]
        # free-run until the firmware's first actuator message (as with PX4): its start-up time does not matter
        config = SitlConfig(transport="udp", port=self.hil_port, speed=speed, autopilot_timeout_s=30.0)
        self.sim = Simulation(self.vehicle, model)
        self.logs: list[str] = []
        self.endpoint = SitlVehicle(self.sim, SensorSuite(self.vehicle, seed=seed), config, log=self.logs.append)
        self.summary: SitlSummary | None = None
        cmd = [sys.executable, "-m", "firmware_bridge.firmware", "--vehicle", str(self.vehicle.source),
               "--hil", f"udp:127.0.0.1:{self.hil_port}", "--gcs-port", str(self.gcs_port),
               "--gcs-output", f"127.0.0.1:{listen_port}", *firmware_args]
        self.process = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                        stdin=subprocess.DEVNULL, env={**os.environ, **(env or {})})
        self.output = ""
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        self.summary = self.endpoint.run()

    def __enter__(self) -> FirmwareRig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def wait_ready(self, timeout_s: float = START_TIMEOUT_S) -> Any:
        """The firmware's first HEARTBEAT on the listener (it has a GPS fix and its endpoint is up)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"the firmware exited (code {self.process.returncode}): {self.communicate()}")
            msg = self.listener.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
            if msg is not None and msg.get_srcComponent() == 1:
                return msg
        raise RuntimeError(f"no HEARTBEAT from the firmware within {timeout_s:.0f} s")

    def communicate(self, timeout_s: float = 10.0) -> str:
        out, err = self.process.communicate(timeout=timeout_s)
        self.output = out + err
        return self.output

    def stop(self, sig: int = signal.SIGTERM) -> int:
        """Signal the firmware (SIGTERM: its clean shutdown), then stop the simulator; the firmware's exit code."""
        if self.process.poll() is None:
            self.process.send_signal(sig)
        try:
            self.communicate()
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.communicate()
        self.endpoint.stop()
        self._thread.join(10.0)
        self.listener.close()
        return self.process.returncode
