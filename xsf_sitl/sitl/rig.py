"""The rig: one simulated vehicle served to one autopilot, as ``serve``, ``fly`` (and ``compare``), ``bench`` and the
tests assemble it.

    Simulation --State--> SensorSuite --samples--> SitlVehicle <--HIL (UDP or TCP)--> autopilot
                 observers read each state                                   (built-in firmware, PX4, a test)

The built-in firmware runs as its own process (:class:`FirmwareProcess`); it says on its stdout when its sockets
are up (``firmware: ready hil=udp:HOST:PORT gcs=HOST:PORT``), with the ports it bound, so every port here may be
0 (ephemeral) and nothing guesses when it is ready.  Over UDP the autopilot binds and the simulator sends to it;
over TCP the simulator listens and the autopilot connects.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
from dataclasses import dataclass, field
from typing import Callable, Sequence

from ..dynamics.simulation import Simulation, State
from ..vehicle import Vehicle
from ..wire.geodesy import DEFAULT_HOME, Home
from .ardupilot import ArduPilotConfig, ArduPilotVehicle
from .endpoint import SitlConfig, SitlSummary, SitlVehicle
from .sensors import SensorSuite

FIRMWARE_START_S = 60.0  # the firmware's ready line comes in well under a second; a minute on a loaded machine
FIRMWARE_STOP_S = 5.0  # after SIGTERM, then it is killed
READY = re.compile(r"firmware: ready hil=(udp|tcp):([^:\s]+):(\d+) gcs=([^:\s]+):(\d+)$")


@dataclass(frozen=True)
class FirmwareReady:
    """What the firmware's ready line says: its HIL link and its ground-station socket (bound ports)."""

    transport: str
    hil_host: str
    hil_port: int
    gcs_host: str
    gcs_port: int


def parse_ready(line: str) -> FirmwareReady | None:
    """The ready line's addresses, or None for any other line."""
    found = READY.search(line.rstrip("\n"))
    if found is None:
        return None
    transport, hil_host, hil_port, gcs_host, gcs_port = found.groups()
    return FirmwareReady(transport, hil_host, int(hil_port), gcs_host, int(gcs_port))


class FirmwareProcess:
    """``python -m firmware_bridge.firmware`` as a child process (it uses the second core; the GIL is not shared).

    ``hil``: "udp:HOST:PORT" (the firmware binds it; port 0: any) or "tcp:HOST:PORT" (it connects there);
    ``gcs_port``: its ground-station UDP port (0: any); ``args``: more firmware flags (``--gcs-output``,
    ``--param``).  A thread reads its stdout (stderr merged unless ``merge_stderr`` is False: then this process's
    stderr) to the end, so it never blocks on a full pipe, and hands every line to ``output`` (None: dropped).
    """

    def __init__(self, vehicle_path: str | os.PathLike, hil: str, gcs_port: int = 0, args: Sequence[str] = (),
                 output: Callable[[str], None] | None = None, merge_stderr: bool = True,
                 env: dict[str, str] | None = None, cwd: str | os.PathLike | None = None) -> None:
        cmd = [sys.executable, "-m", "firmware_bridge.firmware", "--vehicle", str(vehicle_path), "--hil", hil,
               "--gcs-port", str(gcs_port), *args]
        self.output = output
        self.ready: FirmwareReady | None = None
        self._ready_or_gone = threading.Event()
        self.process = subprocess.Popen(cmd, stdout=subprocess.PIPE, stdin=subprocess.DEVNULL,
                                        stderr=subprocess.STDOUT if merge_stderr else None, text=True, cwd=cwd,
                                        env={**os.environ, "MAVLINK20": "1", **(env or {})})
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            if self.ready is None:
                self.ready = parse_ready(line)
                if self.ready is not None:
                    self._ready_or_gone.set()
            if self.output is not None:
                self.output(line.rstrip("\n"))
        self._ready_or_gone.set()

    @property
    def pid(self) -> int:
        return self.process.pid

    def wait_ready(self, timeout_s: float = FIRMWARE_START_S) -> FirmwareReady:
        """Block until the ready line; RuntimeError if the firmware ends first or is not ready within ``timeout_s``."""
        if not self._ready_or_gone.wait(timeout_s):
            raise RuntimeError(f"the built-in firmware was not ready within {timeout_s:.0f} s")
        if self.ready is None:
            raise RuntimeError(f"the built-in firmware exited at start (code {self.process.wait()})")
        return self.ready

    def stop(self, sig: int = signal.SIGTERM, timeout_s: float = FIRMWARE_STOP_S) -> int:
        """Signal it (SIGTERM, SIGINT: its clean shutdown), kill it after ``timeout_s``; its output read to the end.
        Returns its exit code."""
        if self.process.poll() is None:
            self.process.send_signal(sig)
        try:
            self.process.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        self._reader.join(timeout_s)
        return self.process.returncode


@dataclass
class FirmwareOptions:
    """The built-in firmware of a rig: see :class:`FirmwareProcess`."""

    gcs_port: int = 0
    args: Sequence[str] = ()
    output: Callable[[str], None] | None = None
    merge_stderr: bool = True
    env: dict[str, str] | None = None
    cwd: str | os.PathLike | None = None


@dataclass
class Rig:
    """Simulation, sensors, endpoint and (optionally) the built-in firmware; ``run()`` serves until the endpoint
    ends, ``close()`` stops the firmware.  A context manager (``close`` on exit)."""

    sim: Simulation
    sensors: SensorSuite
    endpoint: SitlVehicle | ArduPilotVehicle
    firmware: FirmwareProcess | None = None
    ready: FirmwareReady | None = field(default=None)

    @property
    def port(self) -> int:
        """The HIL port: where the simulator listens (TCP) or sends (UDP)."""
        return self.endpoint.port

    def run(self) -> SitlSummary:
        return self.endpoint.run()

    def close(self) -> int | None:
        """Stop the firmware (if any) and return its exit code."""
        return self.firmware.stop() if self.firmware is not None else None

    def __enter__(self) -> Rig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def build_rig(vehicle: Vehicle, model: str = "flexible", config: SitlConfig | ArduPilotConfig | None = None, *,
              seed: int = 0, noise: bool = True, home: Home = DEFAULT_HOME, sim: Simulation | None = None,
              firmware: FirmwareOptions | None = None, log: Callable[[str], None] = print,
              observers: Sequence[Callable[[State], None]] = (),
              waiting_observers: Sequence[Callable[[State], None]] = ()) -> Rig:
    """Assemble the rig.  ``sim``: a simulation set up by the caller (default :func:`simulation` for the config's
    exchange period, with the model's own step for it); ``firmware``: start the built-in firmware on the HIL link and wait for its ready line (UDP: it
    binds ``config.port``, 0 or None for any, and the endpoint sends to the port it reports; TCP: the endpoint
    listens on ``config.port``, 0 or None for any, and the firmware connects there).  With the built-in firmware a
    lockstep step waits for its answer however long it takes (``SitlConfig.lockstep_timeout_s`` None), so the flight
    does not depend on the machine's load.  ``observers`` and ``waiting_observers``: see :class:`SitlVehicle`.
    An :class:`ArduPilotConfig` serves an ArduPilot SITL instead (``sitl/ardupilot.py``): no firmware, noise-free
    sensors (ArduPilot adds its own errors; ``noise`` unused)."""
    if isinstance(config, ArduPilotConfig):
        if firmware is not None:
            raise ValueError("an ArduPilot rig has no built-in firmware: ArduPilot is the autopilot")
        sim = sim or Simulation(vehicle, model, exchange_period_s=1.0 / config.exchange_hz)
        sensors = SensorSuite(vehicle, home, seed=seed, noise=False)
        return Rig(sim, sensors, ArduPilotVehicle(sim, sensors, config, log=log, observers=tuple(observers),
                                                  waiting_observers=tuple(waiting_observers)))
    config = config or SitlConfig()
    if firmware is not None:
        config.lockstep_timeout_s = None
    sim = sim or Simulation(vehicle, model, exchange_period_s=1.0 / config.exchange_hz)
    sensors = SensorSuite(vehicle, home, seed=seed, noise=noise)
    process: FirmwareProcess | None = None
    ready: FirmwareReady | None = None

    def start(hil: str) -> FirmwareReady:
        nonlocal process
        assert firmware is not None
        process = FirmwareProcess(vehicle.source, hil, firmware.gcs_port, firmware.args, firmware.output,
                                  firmware.merge_stderr, firmware.env, firmware.cwd)
        try:
            return process.wait_ready()
        except BaseException:
            process.stop()
            raise

    if firmware is not None and config.port is None:
        config.port = 0
    if firmware is not None and config.transport == "udp":
        ready = start(f"udp:{config.host}:{config.port}")
        config.port = ready.hil_port
    endpoint = SitlVehicle(sim, sensors, config, log=log, observers=tuple(observers),
                           waiting_observers=tuple(waiting_observers))
    if firmware is not None and config.transport == "tcp":
        try:
            ready = start(f"tcp:127.0.0.1:{endpoint.port}")
        except BaseException:
            endpoint.transport.close()
            raise
    return Rig(sim, sensors, endpoint, process, ready)
