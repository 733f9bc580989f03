"""The built-in reference firmware: an autopilot on PX4's simulator protocol, with a ground-station endpoint.

One loop, clocked by the simulator (lockstep): each id-0 HIL_SENSOR -> estimator -> commander (modes, mission) ->
cascaded PID -> mixer -> one HIL_ACTUATOR_CONTROLS; between two sensor messages the ground-station endpoint is
polled (commands, mission and parameter protocols, telemetry streams).  Because it speaks the same HIL protocol
as PX4, the simulator cannot tell it from PX4.

    python -m firmware_bridge.firmware --vehicle vehicles/xsf.toml --hil udp:127.0.0.1:14560

(UDP: the firmware binds the port, as PX4 with ``simulator_mavlink -u``; TCP: it connects to the simulator.)

Readiness: as soon as its HIL socket is bound (UDP) or connected (TCP) and its ground-station socket is bound, it
prints one line on stdout, flushed: ``firmware: ready hil=udp:HOST:PORT gcs=HOST:PORT`` (``hil=tcp:...``: the
simulator it connected to).  Port 0 in ``--hil udp:HOST:0`` or ``--gcs-port 0`` (the default) binds an
ephemeral port; the line gives the real one.  The process imports no compiled kernels: it is ready well within
a second of its start.

MAVLink 2 signing on the ground-station endpoint: ``--signing-key FILE`` (the 32-byte key, raw or as 64 hex digits)
or the environment variable ``XSF_SIGNING_KEY`` (64 hex digits; the flag wins).  SIGINT or SIGTERM ends the run; the
last lines are the ground-station counters (``gcs.GroundStationLink.summary``) and why it ended.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

from xsf_sitl.wire.geodesy import Home
from xsf_sitl.wire.hil import EXCHANGE_PERIOD_S
from xsf_sitl.vehicle import Vehicle, VehicleError, default_vehicle_path, find_vehicle, load_vehicle

from .airframe import airframe_from_vehicle
from .commander import Commander
from .control import FlightController
from .estimator import StateEstimator, ground_truth, read_sensor
from .gcs import GroundStationLink, bind_socket
from .hil_link import HilLink, HilLinkClosed
from .params import ParamError, Params

DEFAULT_GCS_OUTPUTS = (("127.0.0.1", 14550), ("127.0.0.1", 14540))
SIGNING_KEY_ENV = "XSF_SIGNING_KEY"
SIGNING_KEY_BYTES = 32
READY = "firmware: ready"  # the start of the line saying both sockets are up: "firmware: ready hil=udp:H:P gcs=H:P"
IDLE_POLL_S = 0.05  # while the simulator holds (no sensor frame), the ground-station link is still served


class BuiltinFirmware:
    """Estimator, commander, controller and ground-station link around one HIL link."""

    def __init__(self, vehicle: Vehicle, hil: HilLink, gcs_outputs=DEFAULT_GCS_OUTPUTS, gcs_port: int = 0,
                 gcs_bind: str = "127.0.0.1", signing_key: bytes | None = None,
                 params: dict[str, float] | None = None, log: Callable[[str], None] = print) -> None:
        self.vehicle = vehicle
        self.hil = hil
        self.log = log
        self.params = Params(params)
        self.estimator = StateEstimator()
        self.controller = FlightController(airframe_from_vehicle(vehicle), self.params)
        self.commander: Commander | None = None
        self._gcs_socket = bind_socket(gcs_bind, gcs_port)  # bound now: the ready line reports it
        self._gcs_args = dict(outputs=gcs_outputs, signing_key=signing_key, log=log, sock=self._gcs_socket)
        self.gcs: GroundStationLink | None = None
        self._stop = False
        self._last_time: float | None = None
        self._truth_home: Home | None = None
        self._truth_state = None

    def stop(self) -> None:
        """End ``run()`` at the next frame (safe from a signal handler)."""
        self._stop = True

    @property
    def stopping(self) -> bool:
        return self._stop

    def _ensure_commander(self) -> None:
        if self.commander is None and self.estimator.home is not None:
            self.commander = Commander(self.params, self.estimator.home)
            self.gcs = GroundStationLink(self.commander, self.params, system_id=int(self.params["MAV_SYS_ID"]),
                                         **self._gcs_args)
            self.log(f"firmware: home {self.estimator.home.latitude_deg:.7f}, {self.estimator.home.longitude_deg:.7f}; "
                     f"ground station on UDP {self.gcs.address[0]}:{self.gcs.address[1]}")

    def step(self, frame) -> None:
        """One control cycle for one sensor frame."""
        t = frame.time_usec * 1e-6
        dt = EXCHANGE_PERIOD_S if self._last_time is None else min(max(t - self._last_time, 1e-4), 0.05)
        self._last_time = t
        self.estimator.update(t, read_sensor(frame.sensor), frame.gps)
        self._ensure_commander()
        if self.commander is None:  # no GPS fix yet: motors off
            self.hil.send_actuators(frame.time_usec, [0.0] * 16, False)
            return
        est = self.estimator.estimate()
        # the simulator's truth comes at its own interval (5 ms asked for: most frames, not all): the last one
        self._truth_state = frame.state if frame.state is not None else self._truth_state
        if self.params["EST_GROUND_TRUTH"] >= 1 and self._truth_state is not None:
            if self._truth_home is None:  # heights from where the vehicle stands, as the estimator's home
                s = self._truth_state
                self._truth_home = Home(s.lat * 1e-7, s.lon * 1e-7, s.alt * 1e-3)
                self.commander.home = self._truth_home  # the mission's points in the frame it flies in
            est = ground_truth(self._truth_state, self._truth_home, t)
        setpoint = self.commander.update(est, self.controller.thrust_share)
        actuation = self.controller.update(est, setpoint, dt)
        self.hil.send_actuators(frame.time_usec, actuation.controls(), self.commander.armed)
        self.gcs.poll(t)

    def run(self, connect_timeout_s: float = 60.0) -> str:
        """Serve until the simulator goes away or ``stop()``; returns why it ended."""
        self.log(f"firmware: waiting for the simulator ({self.hil.transport} {self.hil.host}:{self.hil.port})")
        deadline = time.monotonic() + connect_timeout_s
        try:
            hil_host, hil_port = self.hil.open(connect_timeout_s, stop=lambda: self._stop)
            gcs_host, gcs_port = self._gcs_socket.getsockname()[:2]
            self.log(f"{READY} hil={self.hil.transport}:{hil_host}:{hil_port} gcs={gcs_host}:{gcs_port}")
            self.hil.handshake(max(deadline - time.monotonic(), 0.0), stop=lambda: self._stop)
        except HilLinkClosed:
            self.hil.close()
            self._gcs_socket.close()
            raise
        self.log(f"firmware: connected to the simulator ({self.hil.transport} {self.hil.host}:{self.hil.port})")
        try:
            while not self._stop:
                frame = self.hil.next_sensor_frame(IDLE_POLL_S)
                if frame is None:
                    if self.gcs is not None and self._last_time is not None:
                        self.gcs.poll(self._last_time)
                    continue
                self.step(frame)
        except HilLinkClosed as exc:
            return f"simulator link closed: {exc}"
        finally:
            self.hil.close()
            if self.gcs is not None:
                self.gcs.close()
            else:
                self._gcs_socket.close()
        return "stopped"


def parse_signing_key(data: bytes, source: str) -> bytes:
    """A MAVLink 2 signing key file's content: exactly 32 bytes, or 64 hex digits (white space around ignored).

    Raises ValueError naming ``source`` and what was found."""
    key = _hex_key(data.strip())
    if key is not None:
        return key
    if len(data) == SIGNING_KEY_BYTES:
        return bytes(data)
    raise ValueError(f"{source}: a MAVLink 2 signing key is {SIGNING_KEY_BYTES} bytes or {2 * SIGNING_KEY_BYTES} "
                     f"hex digits, found {len(data)} bytes")


def _hex_key(text: bytes) -> bytes | None:
    """The key written as 64 hex digits, or None."""
    if len(text) != 2 * SIGNING_KEY_BYTES:
        return None
    try:
        return bytes.fromhex(text.decode("ascii"))
    except ValueError:  # UnicodeDecodeError included
        return None


def load_signing_key(path: str | None, environ: Mapping[str, str] = os.environ) -> bytes | None:
    """The key from ``--signing-key FILE``, else from ``XSF_SIGNING_KEY`` (hex digits), else None (signing off)."""
    if path:
        try:
            data = Path(path).read_bytes()
        except OSError as exc:
            raise ValueError(f"--signing-key {path}: cannot read: {exc.strerror or exc}") from None
        return parse_signing_key(data, f"--signing-key {path}")
    text = environ.get(SIGNING_KEY_ENV, "").strip()
    if not text:
        return None
    key = _hex_key(text.encode("utf-8"))
    if key is None:
        found = "characters that are not all hex digits" if len(text) == 2 * SIGNING_KEY_BYTES else "characters"
        raise ValueError(f"{SIGNING_KEY_ENV}: a MAVLink 2 signing key is {2 * SIGNING_KEY_BYTES} hex digits, "
                         f"found {len(text)} {found}")
    return key


def _overrides(items: Sequence[str]) -> dict[str, float]:
    """``--param NAME=VALUE`` values; ValueError naming the bad one."""
    overrides = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            overrides[name] = float(value)
        except ValueError:
            raise ValueError(f"--param {item!r}: expected NAME=VALUE with a number") from None
        if not sep or not name:
            raise ValueError(f"--param {item!r}: expected NAME=VALUE with a number")
        try:
            Params({name: overrides[name]})
        except ParamError as exc:
            raise ValueError(f"--param {item!r}: {exc}") from None
    return overrides


def _endpoint(text: str) -> tuple[str, str, int]:
    try:
        transport, host, port = text.split(":")
        if transport not in ("udp", "tcp"):
            raise ValueError
        return transport, host, int(port)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected udp:HOST:PORT or tcp:HOST:PORT, got {text!r}") from None


def _address(text: str) -> tuple[str, int] | None:
    """HOST:PORT, or None for "none" (no stream outputs: the firmware only answers who writes to it)."""
    if text == "none":
        return None
    host, _, port = text.rpartition(":")
    try:
        return host or "127.0.0.1", int(port)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}") from None


def gcs_outputs(given: Sequence[tuple[str, int] | None] | None) -> tuple[tuple[str, int], ...]:
    """The stream outputs from the --gcs-output flags: the defaults when none given, nothing for 'none'."""
    if not given:
        return DEFAULT_GCS_OUTPUTS
    return tuple(a for a in given if a is not None)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m firmware_bridge.firmware", description=__doc__.splitlines()[0])
    p.add_argument("--vehicle", default=str(default_vehicle_path()))
    p.add_argument("--hil", type=_endpoint, default=("udp", "127.0.0.1", 14560),
                   help="simulator link: udp:HOST:PORT (bind) or tcp:HOST:PORT (connect); default udp:127.0.0.1:14560")
    p.add_argument("--gcs-port", type=int, default=0, help="the firmware's own MAVLink UDP port (default: any)")
    p.add_argument("--gcs-bind", default="127.0.0.1")
    p.add_argument("--gcs-output", type=_address, action="append",
                   help="HOST:PORT to stream to (repeatable; default 127.0.0.1:14550 and 127.0.0.1:14540); "
                        "'none': stream to nobody, only answer whoever writes to --gcs-port")
    p.add_argument("--signing-key", metavar="FILE",
                   help=f"MAVLink 2 signing key file (32 bytes or 64 hex digits); default: ${SIGNING_KEY_ENV} (hex), "
                        "else no signing")
    p.add_argument("--param", action="append", default=[], help="NAME=VALUE (repeatable)")
    args = p.parse_args(argv)
    stop_requested: list[int] = []  # a signal before the firmware exists still ends the run, at its start
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _frame: stop_requested.append(signum))
    try:
        vehicle = load_vehicle(find_vehicle(args.vehicle))
        overrides = _overrides(args.param)
        key = load_signing_key(args.signing_key)
        transport, host, port = args.hil
        firmware = BuiltinFirmware(vehicle, HilLink(transport, host, port), gcs_outputs(args.gcs_output),
                                   args.gcs_port, args.gcs_bind, key, overrides,
                                   log=lambda line: print(line, flush=True))
    except (VehicleError, ValueError, OSError) as exc:
        print(f"firmware: error: {exc}", file=sys.stderr)
        return 2
    if key is not None:
        source = f"--signing-key {args.signing_key}" if args.signing_key else SIGNING_KEY_ENV
        print(f"firmware: MAVLink 2 signing on ({source}): unsigned commands, mission and parameter traffic are "
              "rejected", flush=True)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: firmware.stop())
    if stop_requested:
        firmware.stop()
    try:
        reason = firmware.run()
    except HilLinkClosed as exc:  # no simulator came (or a signal came first)
        reason, code = str(exc), 0 if firmware.stopping else 1
    else:
        code = 0
    if firmware.gcs is not None:
        print(firmware.gcs.summary(), flush=True)
    print(f"firmware: ended: {reason}", flush=True, file=sys.stderr if code else sys.stdout)
    return code


if __name__ == "__main__":
    sys.exit(main())
