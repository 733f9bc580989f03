"""The autopilot's side of PX4's simulator protocol, as PX4's ``simulator_mavlink`` module behaves on the wire.

- TCP: the autopilot is the client and retries until the simulator accepts (PX4: "Waiting for simulator to
  accept connection on TCP port 4560").  UDP: the autopilot binds the port, waits for the first datagram and
  answers its sender.
- On connecting it sends one HEARTBEAT (autopilot PX4) and COMMAND_LONG SET_MESSAGE_INTERVAL asking for
  HIL_STATE_QUATERNION every 5000 us; it needs no heartbeat back.
- It answers each HIL_SENSOR with id 0 with one HIL_ACTUATOR_CONTROLS: controls all zero while disarmed, mode
  CUSTOM_MODE_ENABLED with SAFETY_ARMED when armed, flags LOCKSTEP.

Used by the built-in firmware and by the tests' PX4-like autopilot.
"""

from __future__ import annotations

import select
import socket
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from xsf_sitl.wire.hil import STATE_INTERVAL_US, ReadableWait
from xsf_sitl.wire.mavlink import mavlink, mode_flags, parse_datagram

CONNECT_POLL_S = 0.05  # while connecting, how often ``stop`` is asked


class HilLinkClosed(Exception):
    """The simulator went away."""


@dataclass
class SensorFrame:
    """Everything that arrived with one id-0 HIL_SENSOR: the sensor message and the GPS/state messages before it."""

    sensor: object
    gps: object | None = None
    state: object | None = None
    others: list = field(default_factory=list)

    @property
    def time_usec(self) -> int:
        return int(self.sensor.time_usec)


class HilLink:
    """One autopilot link to a simulator (``transport`` "tcp" or "udp")."""

    def __init__(self, transport: str = "tcp", host: str = "127.0.0.1", port: int = 4560,
                 system_id: int = 1, component_id: int = 1, lockstep: bool = True) -> None:
        if transport not in ("tcp", "udp"):
            raise ValueError(f"transport must be tcp or udp, got {transport!r}")
        self.transport, self.host, self.port = transport, host, port
        self.lockstep = lockstep
        self.mav = mavlink.MAVLink(None, system_id, component_id)
        self.mav.robust_parsing = True
        self.sock: socket.socket | None = None
        self.peer: tuple[str, int] | None = None
        self._readable: ReadableWait | None = None
        self._pending: list = []
        self._gps = None
        self._state = None

    # ---------------------------------------------------------------------------------------------- connect
    def connect(self, timeout_s: float = 30.0, stop: Callable[[], bool] = lambda: False) -> None:
        """``open`` then ``handshake``, within ``timeout_s`` together."""
        deadline = time.monotonic() + timeout_s
        self.open(timeout_s, stop)
        self.handshake(max(deadline - time.monotonic(), 0.0), stop)

    def open(self, timeout_s: float = 30.0, stop: Callable[[], bool] = lambda: False) -> tuple[str, int]:
        """TCP: connect to the simulator, retrying; UDP: bind (port 0: an ephemeral one).  Returns the address the
        link is at: the simulator's (TCP) or the bound one (UDP), with the real port.

        Raises HilLinkClosed after ``timeout_s``, or as soon as ``stop()`` is true (checked every 50 ms)."""
        give_up = self._give_up(timeout_s, stop)
        if self.transport == "tcp":
            while True:
                sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                try:
                    sock.connect((self.host, self.port))
                    break
                except OSError:
                    sock.close()
                    give_up(f"simulator accepting a connection on TCP {self.host}:{self.port}")
                    time.sleep(CONNECT_POLL_S)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.sock = sock
            host, port = sock.getpeername()[:2]
        else:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                sock.bind((self.host, self.port))
            except OSError:
                sock.close()
                raise
            self.sock = sock
            host, port = sock.getsockname()[:2]
        self.port = port
        self._readable = ReadableWait(sock)
        return host, port

    def handshake(self, timeout_s: float = 30.0, stop: Callable[[], bool] = lambda: False) -> None:
        """UDP: wait for the simulator's first datagram (its sender is the peer); then, on either transport, send
        the HEARTBEAT and the SET_MESSAGE_INTERVAL request.  Raises HilLinkClosed as ``open`` does."""
        assert self.sock is not None, "open() first"
        give_up = self._give_up(timeout_s, stop)
        if self.transport == "udp":
            while not select.select([self.sock], [], [], CONNECT_POLL_S)[0]:
                give_up(f"datagram from a simulator on UDP {self.host}:{self.port}")
            data, self.peer = self.sock.recvfrom(65536)
            self._queue(data)
        self._send(self.mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 0))
        self._send(self.mav.command_long_encode(0, 0, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, STATE_INTERVAL_US,
                                                0, 0, 0, 0, 0))

    @staticmethod
    def _give_up(timeout_s: float, stop: Callable[[], bool]) -> Callable[[str], None]:
        """A check that raises HilLinkClosed once ``stop()`` is true or ``timeout_s`` has passed."""
        deadline = time.monotonic() + timeout_s

        def give_up(what: str) -> None:
            if stop():
                raise HilLinkClosed(f"stopped while waiting for {what}")
            if time.monotonic() > deadline:
                raise HilLinkClosed(f"no {what}")

        return give_up

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None

    # ---------------------------------------------------------------------------------------------- io
    def _send(self, msg) -> None:
        assert self.sock is not None
        data = msg.pack(self.mav)
        try:
            if self.transport == "tcp":
                self.sock.sendall(data)
            elif self.peer is not None:
                self.sock.sendto(data, self.peer)
        except OSError as exc:
            raise HilLinkClosed(f"send failed: {exc}") from None

    def send_raw(self, data: bytes) -> None:
        """Send arbitrary bytes to the simulator (for robustness tests)."""
        assert self.sock is not None
        if self.transport == "tcp":
            self.sock.sendall(data)
        else:
            self.sock.sendto(data, self.peer)

    def _queue(self, data: bytes) -> None:
        if self.transport == "udp":
            self._pending.extend(parse_datagram(self.mav, data))
        else:
            self._pending.extend(self.mav.parse_buffer(data) or [])

    def _read(self, timeout_s: float) -> None:
        assert self.sock is not None
        assert self._readable is not None
        if not self._readable.wait(timeout_s):
            return
        try:
            if self.transport == "tcp":
                data = self.sock.recv(65536)
                if not data:
                    raise HilLinkClosed("the simulator closed the connection")
            else:
                data, self.peer = self.sock.recvfrom(65536)
        except (ConnectionResetError, ConnectionRefusedError) as exc:
            raise HilLinkClosed(str(exc)) from None
        self._queue(data)

    def next_sensor_frame(self, timeout_s: float = 5.0) -> SensorFrame | None:
        """The next id-0 HIL_SENSOR with the GPS and state messages that came before it; None on time-out."""
        deadline = time.monotonic() + timeout_s
        others: list = []
        while True:
            # a backlog (the simulator free-ran while we were starting) is skipped to the newest sensor message:
            # answering stale frames one by one would leave the loop that many frames late for ever
            newest = max((i for i, m in enumerate(self._pending)
                          if m.get_type() == "HIL_SENSOR" and m.id == 0), default=-1)
            while self._pending:
                msg = self._pending.pop(0)
                newest -= 1
                kind = msg.get_type()
                if kind == "HIL_SENSOR" and msg.id == 0:
                    if newest >= 0:
                        continue  # a newer one is queued
                    frame = SensorFrame(msg, self._gps, self._state, others)
                    self._gps = self._state = None
                    return frame
                if kind == "HIL_GPS":
                    self._gps = msg
                elif kind == "HIL_STATE_QUATERNION":
                    self._state = msg
                else:
                    others.append(msg)
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            self._read(min(remaining, 0.1))

    def send_actuators(self, time_usec: int, controls: Sequence[float], armed: bool) -> None:
        """HIL_ACTUATOR_CONTROLS as PX4 sends it: zeros unless armed, mode CUSTOM_MODE_ENABLED (+ SAFETY_ARMED when
        armed), flags LOCKSTEP in lockstep."""
        values = [float(c) for c in controls] + [0.0] * (16 - len(controls))
        if not armed:
            values = [0.0] * 16
        mode = mode_flags(armed)
        flags = mavlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP if self.lockstep else 0
        self._send(self.mav.hil_actuator_controls_encode(int(time_usec), values[:16], mode, flags))
