"""The rigs of the tests that talk to the simulator or the built-in firmware, on real loopback sockets.

``FirmwareRig``: the simulator (``xsf_sitl.sitl.rig``, rigid model by default) in a thread of the test process on a
loopback UDP HIL link, the firmware its own process, as ``xsf-sitl fly`` and ``serve --autopilot builtin`` run it.
It streams to a listening pymavlink connection on an ephemeral port (never to the fixed 14550/14540) and answers
whoever writes to its ground-station port.  Its output is kept for the tests.  ``Served``: the simulator alone,
for a test autopilot (``serve_autopilot``).
"""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from xsf_sitl.dynamics.simulation import Simulation  # noqa: E402
from xsf_sitl.sitl.endpoint import SitlConfig, SitlSummary  # noqa: E402
from xsf_sitl.sitl.rig import FirmwareOptions, build_rig  # noqa: E402
from xsf_sitl.vehicle import Vehicle, default_vehicle_path, load_vehicle  # noqa: E402

from .helpers import command, wait  # noqa: E402
from .px4_autopilot import Px4LikeAutopilot  # noqa: E402

if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":  # mavutil was imported before MAVLINK20 was set
    mavutil.set_dialect(mavutil.current_dialect)
mavlink = mavutil.mavlink

ROOT = Path(__file__).resolve().parents[1]
START_TIMEOUT_S = 60.0  # firmware start-up: imports and the first GPS fix take a few seconds; 60 s on a loaded machine
GCS = (255, 190)  # the test stations' system and component
ANSWER_S = 3.0  # how long an answer that must come may take on this shared 2-core machine (returns when it comes)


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
    """Simulator thread + firmware process; a context manager.  ``gcs_port``: the firmware's own UDP port (from
    its ready line); ``listener``: a pymavlink connection the firmware streams to.  ``stop()`` ends both and
    returns the firmware's exit code; ``output`` holds its stdout and stderr lines."""

    def __init__(self, firmware_args: Sequence[str] = (), env: Mapping[str, str] | None = None, model: str = "rigid",
                 speed: float = 1.0, vehicle_path: Path | None = None, seed: int = 1) -> None:
        self.vehicle = load_vehicle(vehicle_path or default_vehicle_path())
        self.listener = station("udpin:127.0.0.1:0")
        listen_port = self.listener.port.getsockname()[1]
        # free-run until the firmware's first actuator message (as with PX4): its start-up time does not matter
        config = SitlConfig(transport="udp", port=0, speed=speed, autopilot_timeout_s=30.0)
        self.logs: list[str] = []
        self._lines: list[str] = []
        firmware = FirmwareOptions(args=["--gcs-output", f"127.0.0.1:{listen_port}", *firmware_args],
                                   output=self._lines.append, env=dict(env or {}), cwd=ROOT)
        try:
            self.rig = build_rig(self.vehicle, model, config, seed=seed, firmware=firmware, log=self.logs.append)
        except BaseException:
            self.listener.close()
            raise
        self.sim, self.endpoint, self.process = self.rig.sim, self.rig.endpoint, self.rig.firmware.process
        self.hil_port, self.gcs_port = self.rig.ready.hil_port, self.rig.ready.gcs_port
        self.summary: SitlSummary | None = None
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        self.summary = self.endpoint.run()

    def __enter__(self) -> FirmwareRig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def output(self) -> str:
        """The firmware's output so far (all of it after ``stop()``), stderr merged."""
        return "\n".join(self._lines)

    def wait_ready(self, timeout_s: float = START_TIMEOUT_S) -> Any:
        """The firmware's first HEARTBEAT on the listener (it has a GPS fix and its endpoint is up)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                self.rig.close()
                raise RuntimeError(f"the firmware exited (code {self.process.returncode}): {self.output}")
            msg = self.listener.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
            if msg is not None and msg.get_srcComponent() == 1:
                return msg
        raise RuntimeError(f"no HEARTBEAT from the firmware within {timeout_s:.0f} s")

    def stop(self, sig: int = signal.SIGTERM) -> int:
        """Signal the firmware (SIGTERM: its clean shutdown), then stop the simulator; the firmware's exit code."""
        code = self.rig.firmware.stop(sig, timeout_s=10.0)
        self.endpoint.stop()
        self._thread.join(10.0)
        self.listener.close()
        return code


class Served:
    """The simulator alone (``build_rig`` without firmware) running in a thread; ``summary`` once it has ended.

    TCP: it listens on an ephemeral ``port`` for the autopilot; UDP: it sends to ``port``, which the autopilot has
    bound (``serve_autopilot`` orders the two).  ``logs`` collects its log lines."""

    def __init__(self, vehicle: Vehicle, model: str = "rigid", transport: str = "tcp", sim: Simulation | None = None,
                 noise: bool = True, port: int = 0, observers: Sequence[Callable] = (), **config: Any) -> None:
        self.logs: list[str] = []
        cfg = SitlConfig(transport=transport, port=port, speed=config.pop("speed", 0.0), **config)
        self.rig = build_rig(vehicle, model, cfg, seed=1, noise=noise, sim=sim, log=self.logs.append,
                             observers=observers)
        self.sensors, self.endpoint, self.port = self.rig.sensors, self.rig.endpoint, self.rig.port
        self.summary: SitlSummary | None = None
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        self.summary = self.endpoint.run()

    def join(self, timeout: float = 60.0) -> SitlSummary:
        self.thread.join(timeout)
        if self.thread.is_alive():
            self.endpoint.stop()
            self.thread.join(5.0)
            raise AssertionError("endpoint did not end by itself")
        assert self.summary is not None
        return self.summary


def serve_autopilot(vehicle: Vehicle, transport: str, autopilot: Callable[[int], Px4LikeAutopilot],
                    **served: Any) -> tuple[Served, Px4LikeAutopilot]:
    """A ``Served`` simulator and a started test autopilot ``autopilot(port)`` on one loopback HIL link: over TCP
    the simulator listens first; over UDP the autopilot binds first (port 0) and the simulator sends to its port."""
    if transport == "udp":
        pilot = autopilot(0)
        pilot.start()
        return Served(vehicle, transport="udp", port=pilot.wait_bound(), **served), pilot
    server = Served(vehicle, transport="tcp", **served)
    pilot = autopilot(server.port)
    pilot.start()
    return server, pilot
