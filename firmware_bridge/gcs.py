"""The built-in firmware's ground-station endpoint: MAVLink 2 over UDP, as PX4's ``mavlink`` module behaves.

One UDP socket bound to (``bind``, ``port``).  Everything is sent to each configured output (PX4 streams to
14550, where ground stations listen, and to 14540, where MAVSDK and offboard scripts listen) and to every peer
that has written to the socket (a client behind ``udpout:`` is answered where it wrote from).  Single-threaded:
the firmware loop calls :meth:`GroundStationLink.poll` with the simulation time; stream rates are in simulation
time, mission-protocol time-outs in wall time (a transfer completes while the simulation is paused).

Telemetry (SET_MESSAGE_INTERVAL changes any stream, -1 disables, 0 restores the default; REQUEST_MESSAGE sends
one at once): HEARTBEAT 1 Hz (quadrotor, autopilot PX4, PX4 custom mode), SYS_STATUS 1 Hz, EXTENDED_SYS_STATE
5 Hz, ATTITUDE and ATTITUDE_QUATERNION 20 Hz, GLOBAL_POSITION_INT and LOCAL_POSITION_NED 10 Hz, GPS_RAW_INT
5 Hz, HOME_POSITION 0.5 Hz, MISSION_CURRENT 1 Hz and on change; AUTOPILOT_VERSION on request.  The commander's
events go out at once: STATUSTEXT, MISSION_ITEM_REACHED, and a HEARTBEAT on every mode or arming change.

Commands (COMMAND_LONG and COMMAND_INT, each answered by COMMAND_ACK): COMPONENT_ARM_DISARM (p2 FORCE_ARM_DISARM
forces), NAV_TAKEOFF (p7 altitude AMSL as PX4 -- relative to home for COMMAND_INT in the GLOBAL_RELATIVE_ALT frames
--, NaN: MIS_TAKEOFF_ALT), NAV_LAND, NAV_RETURN_TO_LAUNCH, DO_SET_MODE (PX4 main/sub modes), MISSION_START (p1
first item), DO_SET_MISSION_CURRENT, DO_CHANGE_SPEED (p2), SET_MESSAGE_INTERVAL, REQUEST_MESSAGE,
REQUEST_AUTOPILOT_CAPABILITIES.  Others: UNSUPPORTED; NaN where a number is needed: DENIED.  Every DENIED
comes with a STATUSTEXT (severity WARNING) that says why, as PX4 answers.

Mission protocol (mission_type MISSION; others get MISSION_ACK UNSUPPORTED): upload MISSION_COUNT -> MISSION_REQUEST_INT
per item (0.25 s time-out, 5 re-requests, then OPERATION_CANCELLED) -> MISSION_ITEM_INT (or legacy MISSION_ITEM)
-> MISSION_ACK with the store's verdict (a rejected mission leaves the old one in place).  A first item in frame
GLOBAL with NAV_WAYPOINT is a QGroundControl home line (MAVProxy's ``wp load`` sends it; QGroundControl does
not): it is dropped, the vehicle keeps its own home.  Download MISSION_REQUEST_LIST -> MISSION_COUNT ->
MISSION_REQUEST_INT / MISSION_REQUEST answered in kind.  MISSION_CLEAR_ALL, MISSION_SET_CURRENT.

Parameters: PARAM_REQUEST_LIST (answered PARAMS_PER_POLL per poll), PARAM_REQUEST_READ (name or index), PARAM_SET
(answered with the stored value; a rejected value with the unchanged one and a STATUSTEXT).  Floats are REAL32; the
parameters ``params.INTEGER`` declares are INT32 with PX4's byte-wise encoding (the int32's four bytes in the float
field, as MAVSDK, QGroundControl and MAVProxy expect from PX4); PARAM_SET takes an integer type byte-wise or C-cast
(2 as 2.0).

Signing (``signing_key``, 32 bytes): outgoing messages are signed; incoming ones must be signed with the key,
except HEARTBEAT and RADIO_STATUS (discovery: an unsigned heartbeat's sender is streamed to, but it cannot push a
signed station out of the peer table and does not hold off the link-loss failsafe).  A replayed frame (timestamp
not newer than its stream's last) is rejected; a wrongly signed frame leaves the stream's timestamp alone (pymavlink's
own check records it first, so one forged frame with a far-future timestamp would lock the real station out).

Bad input: malformed datagrams, bad CRCs, truncated frames, unknown ids, unsigned or wrongly signed frames and
messages for other systems are dropped and counted in ``stats`` (``DROPPED``: the kinds; :meth:`dropped`: their
sum).  The counts go out in SYS_STATUS: ``errors_comm`` all dropped frames, ``errors_count1`` bad CRC or framing
(truncated included), ``errors_count2`` unknown message ids, ``errors_count3`` signing rejections, ``errors_count4``
frames for another system or component, ``drop_rate_comm`` dropped per received frame in 1/100 %.  A frame whose
payload is longer than the message's (a newer dialect's extension fields) is accepted, the unknown tail ignored.
Each poll handles at most MAX_MESSAGES_PER_POLL messages; the rest wait in order in a backlog of MAX_BACKLOG, beyond
which they are dropped ("overload"): a flood delays the link, it does not stall the flight loop.  Nothing raises
out of :meth:`poll`.
"""

from __future__ import annotations

import hashlib
import math
import socket
import struct
import time
from collections import Counter, OrderedDict, deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

from xsf_sitl.wire.hil import int16
from xsf_sitl.wire.mavlink import FORCE_ARM_DISARM, PX4_CUSTOM_MAIN_MODE_AUTO, mavlink
from xsf_sitl.wire.mission_file import GLOBAL_FRAMES, RELATIVE_ALT_FRAMES, MissionItem
from xsf_sitl.wire.rotation import euler_from_quat

from .commander import Commander, FlightMode, VehicleStatus, mode_from_px4
from .mission import MAX_ITEMS
from .params import INTEGER, ParamError, Params

Address = tuple[str, int]
DEFAULT_OUTPUTS: tuple[Address, ...] = (("127.0.0.1", 14550), ("127.0.0.1", 14540))

M = mavlink
DEFAULT_INTERVALS_S: dict[int, float | None] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 0.2,
    M.MAVLINK_MSG_ID_ATTITUDE: 0.05,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 0.05,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.1,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0.1,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 0.1,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 0.2,
    M.MAVLINK_MSG_ID_HOME_POSITION: 2.0,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: None,  # on request only
}
POSITION_TARGET_YAW_RATE_IGNORED = M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
POSITION_TARGET_NONE_USED = (  # every field ignored
    M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE | M.POSITION_TARGET_TYPEMASK_Z_IGNORE
    | M.POSITION_TARGET_TYPEMASK_VX_IGNORE | M.POSITION_TARGET_TYPEMASK_VY_IGNORE
    | M.POSITION_TARGET_TYPEMASK_VZ_IGNORE | M.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | M.POSITION_TARGET_TYPEMASK_AY_IGNORE | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | M.POSITION_TARGET_TYPEMASK_YAW_IGNORE | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
ITEM_TIMEOUT_S = 0.25  # mission protocol: wait for a requested item before asking again (wall time)
ITEM_RETRIES = 5  # re-requests of one item before the upload is cancelled
MAX_PEERS = 8  # senders remembered (and streamed to); the least recently heard goes first
MAX_DATAGRAMS_PER_POLL = 256
# work per poll is bounded, so that a flood (one 64 KB datagram holds 3000 frames) cannot stall the flight loop:
MAX_MESSAGES_PER_POLL = 256  # handled per poll; the rest wait in the backlog, in order
MAX_BACKLOG = 4096  # messages parsed and waiting; beyond it they are dropped ("overload")
PARAMS_PER_POLL = 8  # a PARAM_REQUEST_LIST is answered over a few polls, and one more while it runs restarts it
UNSIGNED_ALLOWED = frozenset({M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_RADIO_STATUS})
INTEGER_PARAM_TYPES = frozenset(range(M.MAV_PARAM_TYPE_UINT8, M.MAV_PARAM_TYPE_INT64 + 1))
SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_3D_MAG
           | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_PREARM_CHECK)
CAPABILITIES = (M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
AUTO_MODE_FLAGS = M.MAV_MODE_FLAG_AUTO_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
FIRMWARE_VERSION = (0, 1, 0)  # the xsf-sitl package's
SIGNING_EPOCH_S = 1420070400  # 2015-01-01: MAVLink 2 signing timestamps count 10 us from there
# MISSION_CURRENT's total/mission_state/mission_mode (MAVLink, 2023) exist in pymavlink builds from then on
MISSION_CURRENT_EXTENDED = "mission_state" in M.MAVLink_mission_current_message.fieldnames
UINT16_MAX, UINT8_MAX, INT32_MAX = 65535, 255, 2**31 - 1
SIGNATURE_NEW_STREAM_S = 60.0  # a new signed stream may start at most this far behind our signing clock (MAVLink)
# the kinds of dropped input in ``stats`` and what they mean; SYS_STATUS reports them (module docstring)
DROPPED = {
    "bad_data": "bad CRC or framing",
    "truncated": "truncated frame",
    "unknown_id": "unknown message id",
    "unsigned": "unsigned (signing on)",
    "bad_signature": "wrong signature or replayed",
    "other_target": "for another system or component",
    "overload": "over the backlog limit",
}
SIGNING_REJECTIONS = ("unsigned", "bad_signature")


HEARTBEAT_WALL_S = 1.0  # longest wall-clock gap between two heartbeats


@dataclass
class _Stream:
    """One telemetry stream: its interval (None: off) and when it last went out (sim time)."""

    default_s: float | None
    interval_s: float | None = None
    last_s: float | None = None

    def __post_init__(self) -> None:
        self.interval_s = self.default_s


@dataclass
class _Upload:
    """A mission upload in progress: from whom, how many items, those received so far."""

    system: int
    component: int
    count: int
    items: list[MissionItem] = field(default_factory=list)
    next_seq: int = 0
    requested_at: float = 0.0  # wall time of the last request
    retries: int = 0


class _UdpFanout:
    """What pymavlink writes to: every packet goes to each output and to each peer that has written to us.

    Peers are kept in two tables of ``MAX_PEERS`` each, the least recently heard first out: those that sent an
    accepted frame and, with signing on, guests heard only through an unsigned heartbeat (they cannot crowd out
    the others)."""

    def __init__(self, sock: socket.socket, outputs: Iterable[Address], stats: Counter[str]) -> None:
        self.sock = sock
        self.outputs = [(socket.gethostbyname(host), int(port)) for host, port in outputs]
        self.peers: OrderedDict[Address, None] = OrderedDict()
        self.guests: OrderedDict[Address, None] = OrderedDict()
        self.stats = stats

    def remember(self, address: Address, trusted: bool = True) -> None:
        if not trusted and address in self.peers:
            return
        table = self.peers if trusted else self.guests
        if trusted:
            self.guests.pop(address, None)
        table[address] = None
        table.move_to_end(address)
        while len(table) > MAX_PEERS:
            table.popitem(last=False)

    def destinations(self) -> list[Address]:
        return list(dict.fromkeys([*self.outputs, *self.peers, *self.guests]))

    def write(self, data: bytes) -> None:
        for address in self.destinations():
            try:
                self.sock.sendto(data, address)
            except OSError:  # nobody listening there (ICMP refusal), buffer full, socket closed
                self.stats["send_errors"] += 1


class _Parser(M.MAVLink):
    """pymavlink's parser with a signature check that verifies the signature before it touches the stream's
    timestamp (pymavlink records the timestamp first: a forged frame could set it far ahead)."""

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        signing = self.signing
        digest = hashlib.sha256(signing.secret_key + bytes(msgbuf[:-6])).digest()[:6]
        if digest != bytes(msgbuf[-6:]):
            return False
        low, high = self.mav_sign_unpacker.unpack(msgbuf[-12:-6])
        timestamp = low + (high << 32)
        stream = (msgbuf[-13], srcSystem, srcComponent)
        last = signing.stream_timestamps.get(stream)
        if last is not None and timestamp <= last:
            return False  # replayed, or older than what the stream already sent
        if last is None and timestamp + SIGNATURE_NEW_STREAM_S * 100_000 < signing.timestamp:
            return False
        signing.stream_timestamps[stream] = timestamp
        signing.timestamp = max(signing.timestamp, timestamp)
        return True


def bind_socket(bind: str = "127.0.0.1", port: int = 0) -> socket.socket:
    """The ground-station endpoint's non-blocking UDP socket, bound (port 0: an ephemeral one)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind((bind, port))
        sock.setblocking(False)
    except OSError:
        sock.close()
        raise
    return sock


class GroundStationLink:
    """The firmware's MAVLink endpoint for ground stations and SDKs; see the module docstring."""

    def __init__(self, commander: Commander, params: Params, outputs: Iterable[Address] = DEFAULT_OUTPUTS,
                 bind: str = "127.0.0.1", port: int = 0, system_id: int = 1, component_id: int = 1,
                 signing_key: bytes | None = None, log: Callable[[str], None] = print,
                 sock: socket.socket | None = None) -> None:
        """``sock``: a UDP socket already bound (``bind_socket``) to serve on, instead of binding (``bind``,
        ``port``)."""
        if signing_key is not None and len(signing_key) != 32:
            raise ValueError(f"a MAVLink 2 signing key has 32 bytes, got {len(signing_key)}")
        self.commander = commander
        self.params = params
        self.system_id, self.component_id = system_id, component_id
        self.log = log
        self.stats: Counter[str] = Counter()
        self._sock: socket.socket | None = sock if sock is not None else bind_socket(bind, port)
        try:
            self._out = _UdpFanout(self._sock, outputs, self.stats)
        except OSError:
            self._sock.close()
            raise
        self.address: Address = self._sock.getsockname()
        self.mav = M.MAVLink(self._out, system_id, component_id)
        if signing_key is not None:
            signing = self.mav.signing
            signing.secret_key = bytes(signing_key)
            signing.sign_outgoing = True
            signing.allow_unsigned_callback = lambda _mav, msg_id: msg_id in UNSIGNED_ALLOWED
            signing.timestamp = _signing_timestamp()
        self._streams = {msg_id: _Stream(interval) for msg_id, interval in DEFAULT_INTERVALS_S.items()}
        self._quiet = (math.inf, -math.inf)  # ``_quiet_span``: none yet
        self._builders: dict[int, Callable[[], M.MAVLink_message]] = {
            M.MAVLINK_MSG_ID_HEARTBEAT: self._heartbeat,
            M.MAVLINK_MSG_ID_SYS_STATUS: self._sys_status,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._extended_sys_state,
            M.MAVLINK_MSG_ID_ATTITUDE: self._attitude,
            M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self._attitude_quaternion,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._global_position_int,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._local_position_ned,
            M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: self._position_target_local_ned,
            M.MAVLINK_MSG_ID_GPS_RAW_INT: self._gps_raw_int,
            M.MAVLINK_MSG_ID_HOME_POSITION: self._home_position,
            M.MAVLINK_MSG_ID_MISSION_CURRENT: self._mission_current,
            M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._autopilot_version,
        }
        self._handlers: dict[str, Callable[[M.MAVLink_message], None]] = {
            "HEARTBEAT": self._on_heartbeat,
            "COMMAND_LONG": self._on_command_long,
            "COMMAND_INT": self._on_command_int,
            "MISSION_COUNT": self._on_mission_count,
            "MISSION_ITEM_INT": self._on_mission_item,
            "MISSION_ITEM": self._on_mission_item,
            "MISSION_REQUEST_LIST": self._on_mission_request_list,
            "MISSION_REQUEST_INT": self._on_mission_request,
            "MISSION_REQUEST": self._on_mission_request,
            "MISSION_ACK": self._on_mission_ack,
            "MISSION_CLEAR_ALL": self._on_mission_clear_all,
            "MISSION_SET_CURRENT": self._on_mission_set_current,
            "PARAM_REQUEST_LIST": self._on_param_request_list,
            "PARAM_REQUEST_READ": self._on_param_request_read,
            "PARAM_SET": self._on_param_set,
        }
        self._commands: dict[int, Callable[[Sequence[float], int | None], int]] = {
            M.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm_disarm,
            M.MAV_CMD_NAV_TAKEOFF: self._cmd_takeoff,
            M.MAV_CMD_NAV_LAND: lambda p, frame: self.commander.land(),
            M.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda p, frame: self.commander.return_to_launch(),
            M.MAV_CMD_DO_SET_MODE: self._cmd_set_mode,
            M.MAV_CMD_MISSION_START: self._cmd_mission_start,
            M.MAV_CMD_DO_SET_MISSION_CURRENT: self._cmd_set_mission_current,
            M.MAV_CMD_DO_CHANGE_SPEED: lambda p, frame: self.commander.change_speed(p[1]),
            M.MAV_CMD_SET_MESSAGE_INTERVAL: self._cmd_set_message_interval,
            M.MAV_CMD_REQUEST_MESSAGE: self._cmd_request_message,
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._cmd_request_capabilities,
        }
        self._upload: _Upload | None = None
        self._backlog: deque[tuple[M.MAVLink_message, Address]] = deque()
        self._param_queue: deque[str] = deque()  # PARAM_VALUEs of a PARAM_REQUEST_LIST still to send
        self._requested: list[int] = []  # messages asked for by the command being answered, sent after its ACK
        self._status_cache: VehicleStatus | None = None
        self._now = 0.0
        self._armed = commander.armed
        self._mission_key: tuple[object, ...] | None = None
        self._mission_current_sent: tuple[int, ...] | None = None
        self._statustext_id = 0
        self._heartbeat_wall = -math.inf

    # ---------------------------------------------------------------------------------------------- public
    @property
    def peers(self) -> list[Address]:
        """The addresses that have written to us (accepted frames), most recent last."""
        return list(self._out.peers)

    def dropped(self) -> int:
        """Frames dropped so far, all ``DROPPED`` kinds together."""
        return sum(self.stats[kind] for kind in DROPPED)

    def summary(self) -> str:
        """One line: what was received, sent and dropped (by kind)."""
        kinds = ", ".join(f"{DROPPED[k]} {self.stats[k]}" for k in DROPPED if self.stats[k]) or "none"
        return (f"gcs: {self.stats['received']} messages received in {self.stats['datagrams']} datagrams, "
                f"{self.stats['sent']} sent; dropped {self.dropped()}: {kinds}")

    def poll(self, now_s: float) -> None:
        """Handle every pending datagram, then send the commander's events and the streams due at ``now_s``."""
        if self._sock is None:
            return
        self._now = now_s
        self._status_cache = None
        try:
            if self.mav.signing.sign_outgoing:  # keep the signing clock near real time for new listeners
                self.mav.signing.timestamp = max(self.mav.signing.timestamp, _signing_timestamp())
            self._receive()
            self._send_param_queue()
            self._check_upload(time.monotonic())
            self._send_events()
            self._send_streams(now_s)
            self._send_mission_current_on_change()
        except Exception as exc:  # a bug here must not stop the flight loop
            self.stats["errors"] += 1
            self.log(f"gcs: error: {exc!r}")

    def close(self) -> None:
        """Close the socket; ``poll`` does nothing afterwards."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    # ---------------------------------------------------------------------------------------------- receive
    def _receive(self) -> None:
        """Handle the backlog, then new datagrams, up to MAX_MESSAGES_PER_POLL messages."""
        assert self._sock is not None
        budget = MAX_MESSAGES_PER_POLL
        datagrams = 0
        while True:
            while self._backlog and budget:
                self._dispatch(*self._backlog.popleft())
                budget -= 1
            if not budget or datagrams == MAX_DATAGRAMS_PER_POLL:
                return
            datagrams += 1
            try:
                data, address = self._sock.recvfrom(65535)
            except BlockingIOError:
                return
            except OSError:  # an output nobody listens on answered an earlier datagram with ICMP
                self.stats["socket_errors"] += 1
                continue
            self.stats["datagrams"] += 1
            self._parse_datagram(data, address)

    def _parse_datagram(self, data: bytes, address: Address) -> None:
        """Parse one datagram into the backlog (counting what cannot be parsed)."""
        # a parser per datagram: a truncated frame cannot swallow the start of the next datagram
        parser = _Parser(None, self.system_id, self.component_id)
        parser.robust_parsing = True
        parser.signing = self.mav.signing
        try:
            messages = parser.parse_buffer(data) or []
        except Exception:  # robust parsing reports most faults as BAD_DATA; drop the datagram on any other
            self.stats["bad_data"] += 1
            return
        if parser.buf_len():
            self.stats["truncated"] += 1
        room = MAX_BACKLOG - len(self._backlog)
        self._backlog.extend((msg, address) for msg in messages[:room])
        self.stats["overload"] += max(len(messages) - room, 0)

    def _dispatch(self, msg: M.MAVLink_message, address: Address) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            if "signature" not in str(msg.reason):
                self.stats["bad_data"] += 1
            else:  # MAVLink 2 and the signed flag set: a signature that does not check out
                signed = msg.data[:1] == b"\xfd" and len(msg.data) > 2 and msg.data[2] & M.MAVLINK_IFLAG_SIGNED
                self.stats["bad_signature" if signed else "unsigned"] += 1
            return
        if isinstance(msg, M.MAVLink_unknown):
            self.stats["unknown_id"] += 1
            return
        if (msg.get_srcSystem(), msg.get_srcComponent()) == (self.system_id, self.component_id):
            self.stats["own_echo"] += 1  # our own traffic looped back
            return
        self.stats["received"] += 1
        trusted = msg.get_signed() or not self.mav.signing.sign_outgoing
        self._out.remember(address, trusted)
        handler = self._handlers.get(kind)
        if handler is None:
            self.stats["ignored"] += 1
            return
        if getattr(msg, "target_system", 0) not in (0, self.system_id) or \
                getattr(msg, "target_component", 0) not in (0, self.component_id):
            self.stats["other_target"] += 1
            return
        if not trusted and kind == "HEARTBEAT":
            return  # discovery only: an unsigned heartbeat does not count as the ground station's
        try:
            handler(msg)
        except Exception as exc:  # an absurd field must not stop the other messages
            self.stats["handler_errors"] += 1
            self.log(f"gcs: error handling {kind}: {exc!r}")

    # ---------------------------------------------------------------------------------------------- send
    def _send(self, msg: M.MAVLink_message) -> None:
        self.mav.send(msg)
        self.stats["sent"] += 1

    def _send_message(self, msg_id: int) -> None:
        if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            self._heartbeat_wall = time.monotonic()
        try:
            self._send(self._builders[msg_id]())
        except (ValueError, OverflowError, struct.error) as exc:  # a non-finite or out-of-range field
            self.stats["send_errors"] += 1
            self.log(f"gcs: cannot send message {msg_id}: {exc!r}")

    def _statustext(self, severity: int, text: str) -> None:
        """STATUSTEXT, in 50-byte chunks with a shared id when longer (MAVLink 2)."""
        data = text.encode("utf-8")
        chunks = [data[i:i + 50] for i in range(0, len(data), 50)] or [b""]
        if len(chunks) == 1:
            self._send(self.mav.statustext_encode(severity, chunks[0]))
            return
        if len(chunks[-1]) == 50:
            chunks.append(b"")  # the receiver needs a terminating chunk
        self._statustext_id = self._statustext_id % 65535 + 1
        for seq, chunk in enumerate(chunks):
            self._send(self.mav.statustext_encode(severity, chunk, self._statustext_id, seq))

    def _send_events(self) -> None:
        heartbeat = False
        for kind, value in self.commander.pop_events():
            if kind == "statustext" and isinstance(value, tuple):
                severity, text = value
                self._statustext(int(severity), str(text))
            elif kind == "item_reached" and isinstance(value, int):
                self._send(self.mav.mission_item_reached_encode(value))
            elif kind == "mode":
                heartbeat = True
        if self.commander.armed != self._armed:
            self._armed = self.commander.armed
            heartbeat = True
        if heartbeat:
            self._send_message(M.MAVLINK_MSG_ID_HEARTBEAT)

    def _send_mission_current_on_change(self) -> None:
        # cheap change detection first: the mission state changes only with one of these
        mission = self.commander.mission
        key = (self.commander.mode, mission.current, len(mission.items), mission.revision)
        if key != self._mission_key:
            self._mission_key = key
            if self._mission_current_fields() != self._mission_current_sent:
                self._send_message(M.MAVLINK_MSG_ID_MISSION_CURRENT)

    def _send_streams(self, now_s: float) -> None:
        if not self._quiet[0] <= now_s < self._quiet[1]:  # some stream may be due
            for msg_id, stream in self._streams.items():
                interval, last = stream.interval_s, stream.last_s
                if interval is None or (last is not None and last <= now_s < last + interval - 1e-9):
                    continue
                self._send_message(msg_id)
                # drift-free while on time; restarted after a gap or when time went back
                stream.last_s = now_s if last is None or not last <= now_s < last + 2.0 * interval else last + interval
            self._quiet = self._quiet_span()
        # streams run on simulated time, but ground stations judge the link by the wall clock: while the
        # simulation is slow or holding, a heartbeat still goes out at least once per wall-clock second
        if time.monotonic() - self._heartbeat_wall >= HEARTBEAT_WALL_S + 0.1:
            self._send_message(M.MAVLINK_MSG_ID_HEARTBEAT)

    def _quiet_span(self) -> tuple[float, float]:
        """The simulated times [from, until) in which no stream is due: from the latest stream's last sending to the
        earliest next one (empty while a stream has not gone out yet).  A poll in it skips the streams."""
        active = [s for s in self._streams.values() if s.interval_s is not None]
        if any(s.last_s is None for s in active):
            return math.inf, -math.inf
        return (max((s.last_s for s in active), default=-math.inf),  # type: ignore[type-var]
                min((s.last_s + s.interval_s - 1e-9 for s in active), default=math.inf))  # type: ignore[operator]

    # ---------------------------------------------------------------------------------------------- telemetry
    def _status(self) -> VehicleStatus:
        if self._status_cache is None:
            self._status_cache = self.commander.status()
        return self._status_cache

    def _time_boot_ms(self) -> int:
        return int(max(self._now, 0.0) * 1000.0) & 0xFFFFFFFF

    def _heartbeat(self) -> M.MAVLink_message:
        mode = self.commander.mode
        base_mode = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if mode.value[0] == PX4_CUSTOM_MAIN_MODE_AUTO:  # what PX4 reports in its auto modes
            base_mode |= AUTO_MODE_FLAGS
        if self.commander.armed:
            base_mode |= M.MAV_MODE_FLAG_SAFETY_ARMED
        state = M.MAV_STATE_ACTIVE if self.commander.armed else M.MAV_STATE_STANDBY
        return self.mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base_mode, mode.custom_mode, state)

    def _sys_status(self) -> M.MAVLink_message:
        status = self._status()
        health = SENSORS if status.gps_ok else SENSORS & ~(M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_PREARM_CHECK)
        # no battery model: voltage UINT16_MAX, current and remaining -1 (unknown); input errors as the module says
        stats, dropped = self.stats, self.dropped()
        rate = round(10_000 * dropped / max(dropped + stats["received"], 1))
        counts = (dropped, stats["bad_data"] + stats["truncated"], stats["unknown_id"],
                  sum(stats[k] for k in SIGNING_REJECTIONS), stats["other_target"])
        return self.mav.sys_status_encode(SENSORS, SENSORS, health, 0, UINT16_MAX, -1, -1, rate,
                                          *(min(n, UINT16_MAX) for n in counts))

    def _extended_sys_state(self) -> M.MAVLink_message:
        return self.mav.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED, self._status().landed_state)

    def _attitude(self) -> M.MAVLink_message:
        status = self._status()
        roll, pitch, yaw = euler_from_quat(status.attitude_wxyz)
        p, q, r = (float(v) for v in status.rates_frd)
        return self.mav.attitude_encode(self._time_boot_ms(), roll, pitch, yaw, p, q, r)

    def _attitude_quaternion(self) -> M.MAVLink_message:
        status = self._status()
        w, x, y, z = (float(v) for v in status.attitude_wxyz)
        p, q, r = (float(v) for v in status.rates_frd)
        return self.mav.attitude_quaternion_encode(self._time_boot_ms(), w, x, y, z, p, q, r)

    def _global_position_int(self) -> M.MAVLink_message:
        status = self._status()
        vn, ve, vd = (float(v) for v in status.velocity_ned)
        heading = math.degrees(euler_from_quat(status.attitude_wxyz)[2]) % 360.0
        return self.mav.global_position_int_encode(
            self._time_boot_ms(), _e7(status.latitude_deg), _e7(status.longitude_deg),
            _int32(status.altitude_amsl_m * 1000.0), _int32(status.relative_altitude_m * 1000.0),
            int16(vn * 100.0), int16(ve * 100.0), int16(vd * 100.0), round(heading * 100.0) % 36000)

    def _local_position_ned(self) -> M.MAVLink_message:
        status = self._status()
        x, y, z = (float(v) for v in status.position_ned)
        vx, vy, vz = (float(v) for v in status.velocity_ned)
        return self.mav.local_position_ned_encode(self._time_boot_ms(), x, y, z, vx, vy, vz)

    def _position_target_local_ned(self) -> M.MAVLink_message:
        """The controller's position, velocity and acceleration set-point (all zero with no position set-point;
        type_mask then says none is used)."""
        sp = self._status().setpoint
        flying = sp is not None and sp.kind == "position"
        x, y, z = (float(v) for v in sp.position_ned) if flying else (0.0, 0.0, 0.0)
        vx, vy, vz = (float(v) for v in sp.velocity_ned) if flying else (0.0, 0.0, 0.0)
        ax, ay, az = (float(v) for v in sp.acceleration_ned) if flying else (0.0, 0.0, 0.0)
        mask = POSITION_TARGET_YAW_RATE_IGNORED if flying else POSITION_TARGET_NONE_USED
        return self.mav.position_target_local_ned_encode(self._time_boot_ms(), M.MAV_FRAME_LOCAL_NED, mask, x, y, z,
                                                         vx, vy, vz, ax, ay, az, sp.yaw_rad if flying else 0.0, 0.0)

    def _gps_raw_int(self) -> M.MAVLink_message:
        status = self._status()
        vn, ve = float(status.velocity_ned[0]), float(status.velocity_ned[1])
        speed = math.hypot(vn, ve)
        course = round(math.degrees(math.atan2(ve, vn)) % 360.0 * 100.0) % 36000 if speed > 0.2 else UINT16_MAX
        fix = M.GPS_FIX_TYPE_3D_FIX if status.gps_ok else M.GPS_FIX_TYPE_NO_FIX
        # the estimate, not the receiver: accuracy and satellites unknown
        return self.mav.gps_raw_int_encode(
            int(max(self._now, 0.0) * 1e6), fix, _e7(status.latitude_deg), _e7(status.longitude_deg),
            _int32(status.altitude_amsl_m * 1000.0), UINT16_MAX, UINT16_MAX, min(int(speed * 100.0), UINT16_MAX - 1),
            course, UINT8_MAX)

    def _home_position(self) -> M.MAVLink_message:
        home = self.commander.home
        return self.mav.home_position_encode(
            _e7(home.latitude_deg), _e7(home.longitude_deg), _int32(home.altitude_m * 1000.0),
            0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(max(self._now, 0.0) * 1e6))

    def _mission_current_fields(self) -> tuple[int, ...]:
        status = self._status()
        in_mission = status.mode == FlightMode.MISSION
        if status.mission_count == 0:
            state = M.MISSION_STATE_NO_MISSION
        elif status.mission_finished:
            state = M.MISSION_STATE_COMPLETE
        else:
            state = M.MISSION_STATE_ACTIVE if in_mission else M.MISSION_STATE_NOT_STARTED
        return status.mission_current, status.mission_count, state, 1 if in_mission else 2

    def _mission_current(self) -> M.MAVLink_message:
        fields = self._mission_current_fields()
        self._mission_current_sent = fields
        return self.mav.mission_current_encode(*(fields if MISSION_CURRENT_EXTENDED else fields[:1]))

    def _autopilot_version(self) -> M.MAVLink_message:
        major, minor, patch = FIRMWARE_VERSION
        version = major << 24 | minor << 16 | patch << 8 | M.FIRMWARE_VERSION_TYPE_DEV
        return self.mav.autopilot_version_encode(CAPABILITIES, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                                 0, 0, self.system_id)

    # ---------------------------------------------------------------------------------------------- commands
    def _on_heartbeat(self, msg: M.MAVLink_message) -> None:
        if msg.type == M.MAV_TYPE_GCS:
            self.commander.gcs_heartbeat()

    def _on_command_long(self, msg: M.MAVLink_message) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._run_command(msg, msg.command, params, None)

    def _on_command_int(self, msg: M.MAVLink_message) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        self._run_command(msg, msg.command, params, msg.frame)

    def _run_command(self, msg: M.MAVLink_message, command: int, params: Sequence[float],
                     frame: int | None) -> None:
        handler = self._commands.get(command)
        if handler is None:
            self.stats["unsupported_command"] += 1
            result = M.MAV_RESULT_UNSUPPORTED
        else:
            result = handler(params, frame)
        self._send(self.mav.command_ack_encode(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))
        requested, self._requested = self._requested, []
        for msg_id in requested:
            self._send_message(msg_id)

    def _deny(self, command: str, why: str) -> int:
        """Refuse a command and say why in a STATUSTEXT, as PX4 does (at most 50 characters: one message)."""
        self._statustext(M.MAV_SEVERITY_WARNING, f"{command} denied: {why}")
        return M.MAV_RESULT_DENIED

    def _cmd_arm_disarm(self, p: Sequence[float], frame: int | None) -> int:
        if p[0] not in (0.0, 1.0):  # NaN included
            return self._deny("arm", f"param1 {p[0]:g} is not 0 or 1")
        return self.commander.arm(p[0] == 1.0, force=p[1] == FORCE_ARM_DISARM)

    def _cmd_takeoff(self, p: Sequence[float], frame: int | None) -> int:
        altitude = p[6]
        if not math.isfinite(altitude):
            return self.commander.takeoff(None)
        if frame not in RELATIVE_ALT_FRAMES:  # COMMAND_LONG and global frames: AMSL, as PX4 (QGroundControl sends AMSL)
            home_m = self.commander.home.altitude_m
            if altitude <= home_m:
                return self._deny("takeoff", f"{altitude:.1f} m AMSL, home is {home_m:.1f} m AMSL")
            altitude -= home_m
        return self.commander.takeoff(altitude)

    def _cmd_set_mode(self, p: Sequence[float], frame: int | None) -> int:
        if not _finite(p[0], p[1], p[2]):
            return self._deny("set mode", "mode numbers not finite")
        if not int(p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return M.MAV_RESULT_UNSUPPORTED
        mode = mode_from_px4(int(p[1]), int(p[2]))
        return M.MAV_RESULT_UNSUPPORTED if mode is None else self.commander.set_mode(mode)

    def _cmd_mission_start(self, p: Sequence[float], frame: int | None) -> int:
        mission = self.commander.mission
        if math.isfinite(p[0]) and p[0] >= 0 and mission.items and not mission.set_current(int(p[0])):
            return self._deny("mission start", f"no mission item {int(p[0])}")
        return self.commander.start_mission()

    def _cmd_set_mission_current(self, p: Sequence[float], frame: int | None) -> int:
        if not _finite(p[0]) or not self.commander.mission.set_current(int(p[0])):
            return self._deny("mission current", f"no mission item {p[0]:g}")
        return M.MAV_RESULT_ACCEPTED

    def _cmd_set_message_interval(self, p: Sequence[float], frame: int | None) -> int:
        if not _finite(p[0], p[1]):
            return self._deny("message interval", "not finite")
        stream = self._streams.get(int(p[0]))
        if stream is None:
            return M.MAV_RESULT_UNSUPPORTED
        self._quiet = (math.inf, -math.inf)  # the next poll looks at every stream again
        if p[1] == -1:
            stream.interval_s = None
        elif p[1] == 0:
            stream.interval_s = stream.default_s
        elif p[1] > 0:
            stream.interval_s = p[1] * 1e-6
        else:
            return self._deny("message interval", f"{p[1]:g} us < 0")
        return M.MAV_RESULT_ACCEPTED

    def _cmd_request_message(self, p: Sequence[float], frame: int | None) -> int:
        if not _finite(p[0]):
            return self._deny("request message", "message id not finite")
        if int(p[0]) not in self._builders:
            return M.MAV_RESULT_UNSUPPORTED
        self._requested.append(int(p[0]))
        return M.MAV_RESULT_ACCEPTED

    def _cmd_request_capabilities(self, p: Sequence[float], frame: int | None) -> int:
        self._requested.append(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        return M.MAV_RESULT_ACCEPTED

    # ---------------------------------------------------------------------------------------------- mission
    def _mission_ack(self, system: int, component: int, result: int,
                     mission_type: int = M.MAV_MISSION_TYPE_MISSION) -> None:
        self._send(self.mav.mission_ack_encode(system, component, result, mission_type))

    def _other_mission_type(self, msg: M.MAVLink_message) -> bool:
        """True (and answered UNSUPPORTED) for fence and rally transfers."""
        if msg.mission_type == M.MAV_MISSION_TYPE_MISSION:
            return False
        self.stats["mission_type_unsupported"] += 1
        self._mission_ack(msg.get_srcSystem(), msg.get_srcComponent(), M.MAV_MISSION_UNSUPPORTED, msg.mission_type)
        return True

    def _request_item(self, upload: _Upload) -> None:
        upload.requested_at = time.monotonic()
        self._send(self.mav.mission_request_int_encode(upload.system, upload.component, upload.next_seq))

    def _on_mission_count(self, msg: M.MAVLink_message) -> None:
        if self._other_mission_type(msg):
            return
        system, component = msg.get_srcSystem(), msg.get_srcComponent()
        self._upload = None  # a new count restarts any transfer
        if msg.count > MAX_ITEMS:
            self._mission_ack(system, component, M.MAV_MISSION_NO_SPACE)
        elif msg.count == 0:
            self.commander.mission.clear()
            self._mission_ack(system, component, M.MAV_MISSION_ACCEPTED)
        else:
            self._upload = _Upload(system, component, msg.count)
            self._request_item(self._upload)

    def _on_mission_item(self, msg: M.MAVLink_message) -> None:
        upload = self._upload
        if upload is None or (msg.get_srcSystem(), msg.get_srcComponent()) != (upload.system, upload.component) \
                or msg.mission_type != M.MAV_MISSION_TYPE_MISSION:
            self.stats["mission_item_unexpected"] += 1
            return
        if msg.seq != upload.next_seq:
            self.stats["mission_item_out_of_sequence"] += 1
            self._request_item(upload)
            return
        item = _item_from_message(msg, len(upload.items))
        if msg.seq == 0 and item.frame == M.MAV_FRAME_GLOBAL and item.command == M.MAV_CMD_NAV_WAYPOINT:
            self.stats["home_line_dropped"] += 1
        else:
            upload.items.append(item)
        upload.next_seq += 1
        upload.retries = 0
        if upload.next_seq < upload.count:
            self._request_item(upload)
            return
        self._upload = None
        result, index = self.commander.mission.replace(upload.items)
        self._mission_ack(upload.system, upload.component, result)
        if result == M.MAV_MISSION_ACCEPTED:
            self.log(f"gcs: mission of {len(upload.items)} items accepted")
        else:
            name = M.enums["MAV_MISSION_RESULT"][result].name
            text = f"mission rejected: {name}" + (f" at item {index}" if index is not None else "")
            self.log(f"gcs: {text}")
            self._statustext(M.MAV_SEVERITY_WARNING, text)

    def _check_upload(self, wall_s: float) -> None:
        upload = self._upload
        if upload is None or wall_s - upload.requested_at < ITEM_TIMEOUT_S:
            return
        if upload.retries >= ITEM_RETRIES:
            self._upload = None
            self.stats["mission_upload_cancelled"] += 1
            self._mission_ack(upload.system, upload.component, M.MAV_MISSION_OPERATION_CANCELLED)
            self.log(f"gcs: mission upload abandoned: item {upload.next_seq} never came")
            self._statustext(M.MAV_SEVERITY_WARNING, "mission upload timed out")
            return
        upload.retries += 1
        self.stats["mission_item_rerequested"] += 1
        self._request_item(upload)

    def _on_mission_request_list(self, msg: M.MAVLink_message) -> None:
        if self._other_mission_type(msg):
            return
        self._send(self.mav.mission_count_encode(msg.get_srcSystem(), msg.get_srcComponent(),
                                                 len(self.commander.mission.items)))

    def _on_mission_request(self, msg: M.MAVLink_message) -> None:
        if self._other_mission_type(msg):
            return
        mission = self.commander.mission
        system, component = msg.get_srcSystem(), msg.get_srcComponent()
        if not 0 <= msg.seq < len(mission.items):
            self._mission_ack(system, component, M.MAV_MISSION_INVALID_SEQUENCE)
            return
        item = mission.items[msg.seq]
        current = int(msg.seq == mission.current)
        head = (system, component, msg.seq, item.frame, item.command, current, item.autocontinue,
                item.param1, item.param2, item.param3, item.param4)
        if msg.get_type() == "MISSION_REQUEST_INT":
            scale = 1e7 if item.frame in GLOBAL_FRAMES else 1.0
            self._send(self.mav.mission_item_int_encode(*head, _int32(item.x * scale), _int32(item.y * scale), item.z))
        else:
            self._send(self.mav.mission_item_encode(*head, item.x, item.y, item.z))

    def _on_mission_ack(self, msg: M.MAVLink_message) -> None:
        upload = self._upload
        if upload is not None and (msg.get_srcSystem(), msg.get_srcComponent()) == (upload.system, upload.component):
            self._upload = None  # the ground station gave up its upload
            self.log(f"gcs: mission upload ended by the ground station (result {msg.type})")

    def _on_mission_clear_all(self, msg: M.MAVLink_message) -> None:
        if self._other_mission_type(msg):
            return
        self.commander.mission.clear()
        self._mission_ack(msg.get_srcSystem(), msg.get_srcComponent(), M.MAV_MISSION_ACCEPTED)

    def _on_mission_set_current(self, msg: M.MAVLink_message) -> None:
        if not self.commander.mission.set_current(msg.seq):
            self._statustext(M.MAV_SEVERITY_WARNING, f"no mission item {msg.seq}")
        self._send_message(M.MAVLINK_MSG_ID_MISSION_CURRENT)

    # ---------------------------------------------------------------------------------------------- parameters
    def _param_value(self, name: str) -> None:
        names = self.params.names()
        value, kind = self.params[name], M.MAV_PARAM_TYPE_REAL32
        if name in INTEGER:  # PX4's byte-wise encoding: the int32's bytes in the float field
            value, kind = struct.unpack("<f", struct.pack("<i", int(value)))[0], M.MAV_PARAM_TYPE_INT32
        self._send(self.mav.param_value_encode(name.encode("ascii"), value, kind, len(names), names.index(name)))

    def _on_param_request_list(self, msg: M.MAVLink_message) -> None:
        self._param_queue = deque(self.params.names())

    def _send_param_queue(self) -> None:
        for _ in range(min(PARAMS_PER_POLL, len(self._param_queue))):
            self._param_value(self._param_queue.popleft())

    def _on_param_request_read(self, msg: M.MAVLink_message) -> None:
        names = self.params.names()
        if msg.param_index >= 0:
            name = names[msg.param_index] if msg.param_index < len(names) else None
        else:
            name = msg.param_id if msg.param_id in names else None
        if name is None:
            self.stats["param_unknown"] += 1
            return
        self._param_value(name)

    def _on_param_set(self, msg: M.MAVLink_message) -> None:
        name = msg.param_id
        try:
            self.params.set(name, _param_from_wire(msg.param_value, msg.param_type))
        except ParamError as exc:
            self.stats["param_rejected"] += 1
            self._statustext(M.MAV_SEVERITY_WARNING, str(exc))
            if name not in self.params.names():
                return
        self._param_value(name)


# ------------------------------------------------------------------------------------------------- helpers
def _signing_timestamp() -> int:
    """Now in MAVLink 2 signing units (10 us since 2015-01-01)."""
    return int((time.time() - SIGNING_EPOCH_S) * 100_000)


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def _int32(value: float) -> int:
    """A float as an int32 field: rounded, clamped, 0 if not finite."""
    return round(min(max(value, -INT32_MAX), INT32_MAX)) if math.isfinite(value) else 0


def _e7(degrees: float) -> int:
    return _int32(degrees * 1e7)


def _item_from_message(msg: M.MAVLink_message, seq: int) -> MissionItem:
    """A received MISSION_ITEM_INT (x/y: degrees * 1e7 in global frames) or MISSION_ITEM as stored item ``seq``."""
    scale = 1e7 if msg.get_type() == "MISSION_ITEM_INT" and msg.frame in GLOBAL_FRAMES else 1.0
    return MissionItem(seq, msg.frame, msg.command, msg.current, msg.autocontinue, msg.param1, msg.param2,
                       msg.param3, msg.param4, msg.x / scale, msg.y / scale, msg.z)


def _param_from_wire(value: float, param_type: int) -> float:
    """PARAM_SET's value.  An integer type may come C-cast (2 as 2.0) or byte-wise (2 as the float whose bits are
    the int32 2, what MAVSDK, QGroundControl and MAVProxy send to PX4); a value of an integer type that is not a
    finite whole number (small ints byte-wise are denormals, negative ones NaN) is taken as byte-wise."""
    if param_type in INTEGER_PARAM_TYPES and not (math.isfinite(value) and value == int(value)):
        return float(struct.unpack("<i", struct.pack("<f", value))[0])
    return value
