"""The ground station's side of MAVLink: :class:`GroundStation`, one client to one vehicle, used by ``fly``,
``xsf-sitl upload`` (``tools/upload_mission.py``) and the tests.

On the wire (MAVLink developer guide, "Mission Protocol" and "Command Protocol"), as system 255 component 190
(QGroundControl's ids), MAVLink 2, sending a GCS HEARTBEAT every second while it listens (a vehicle listening for
``udpout:`` learns our address from it):

1. Find the vehicle: a HEARTBEAT from an autopilot, component ``target_component`` (1), not a GCS, autopilot not
   INVALID (:meth:`GroundStation.wait_for_autopilot`).
2. Upload: MISSION_COUNT (mission_type MISSION), resent every ``retry_timeout_s`` (1.5 s, the protocol's default)
   until the first request, at most 5 retries; each MISSION_REQUEST_INT -- or legacy MISSION_REQUEST, answered the
   same way as the guide says -- gets its MISSION_ITEM_INT (x/y as degrees * 1e7 in global frames, metres * 1e4 in
   local ones, the frame as given: GLOBAL_RELATIVE_ALT and its _INT twin alike); re-requests are answered again,
   item retries being the vehicle's job (we give up after 5 silent ``retry_timeout_s``).  The upload ends with the
   vehicle's MISSION_ACK: ACCEPTED, or a MAV_MISSION_RESULT error, raised as :class:`UploadError` naming the
   result and the item it answered.
3. Verify (optional): MISSION_REQUEST_LIST -> MISSION_COUNT, MISSION_REQUEST_INT per item (0.25 s timeout, 5
   retries), our MISSION_ACK; every item must come back with the same command, frame (an _INT frame equal to its
   twin), autocontinue, param1..4 (to 1e-5 relative: PX4 keeps yaw in radians; a yaw param4 modulo 360, PX4 wraps
   it to 0..360), x/y within one unit (1e-7 deg) and z within 1 mm.  A home line sent as item 0 may be missing
   from the read-back (the built-in firmware drops it and keeps its own home).
4. Arm and start (optional): MISSION_SET_CURRENT 0 until MISSION_CURRENT says 0 (a vehicle that kept the
   progress of an identical earlier mission would otherwise resume at its end), COMPONENT_ARM_DISARM (p1 = 1),
   then, with a PX4 heartbeat, DO_SET_MODE p1 = CUSTOM_MODE_ENABLED | SAFETY_ARMED (what MAVSDK sends once armed),
   p2 = AUTO, p3 = MISSION, sent again every second until the vehicle's HEARTBEAT shows AUTO.MISSION (PX4 acks the
   command but refuses the mode, "currently not available", for about a second after an upload), 10 s at most; if
   the vehicle answers UNSUPPORTED, or for other autopilots, MISSION_START for all items.  Each command waits for
   its COMMAND_ACK, 4 tries 0.5 s apart (MAVSDK's policy), IN_PROGRESS extends the wait.
5. Watch a flight (:meth:`GroundStation.watch`): HEARTBEATs (armed or not), MISSION_CURRENT, MISSION_ITEM_REACHED
   and STATUSTEXT until the vehicle, having flown, is disarmed; the result is a :class:`FlightWatch`.

Timeouts raise :class:`UploadTimeout` (an UploadError) naming what was awaited.
"""

from __future__ import annotations

import math
import os
import struct
import time
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, Callable, NamedTuple, Sequence

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from .mavlink import (PX4_CUSTOM_MAIN_MODE_AUTO, PX4_CUSTOM_SUB_MODE_AUTO_MISSION, enum_name,  # noqa: E402
                      mode_flags, px4_custom_mode, px4_mode_name)
from .mission_file import GLOBAL_FRAMES, Mission, MissionItem, command_name  # noqa: E402

if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":  # mavutil was imported before MAVLINK20 was set
    mavutil.set_dialect(mavutil.current_dialect)
mavlink = mavutil.mavlink
M = mavlink

GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = M.MAV_COMP_ID_MISSIONPLANNER
DEFAULT_CONNECTION = "udpin:0.0.0.0:14540"
CONNECTION_SCHEMES = ("udpin:", "udpout:", "udp:", "tcp:", "tcpin:")
RETRY_TIMEOUT_S = 1.5  # mission protocol default timeout
ITEM_RETRY_TIMEOUT_S = 0.25  # mission protocol timeout for mission items
RETRIES = 5
COMMAND_TRIES = 4
COMMAND_RETRY_S = 0.5
HEARTBEAT_PERIOD_S = 1.0
ALTITUDE_TOLERANCE_M = 1e-3
PARAM_RELATIVE_TOLERANCE = 1e-5  # float32 round-off after a unit conversion (PX4 stores yaw in radians)
# Commands whose param4 is a yaw angle (degrees), which PX4 reads back wrapped to 0..360.
YAW_PARAM4_COMMANDS = frozenset({M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_UNLIM, M.MAV_CMD_NAV_LAND,
                                 M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_VTOL_TAKEOFF, M.MAV_CMD_NAV_VTOL_LAND})
LOCAL_FRAMES = frozenset({M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_ENU, M.MAV_FRAME_LOCAL_OFFSET_NED,
                          M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED, M.MAV_FRAME_LOCAL_FRD,
                          M.MAV_FRAME_LOCAL_FLU})
_FRAME_TWINS = {M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                M.MAV_FRAME_GLOBAL_INT: M.MAV_FRAME_GLOBAL,
                M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: M.MAV_FRAME_GLOBAL_TERRAIN_ALT}  # the _INT frames are the same
PX4_AUTO_MISSION = px4_custom_mode(PX4_CUSTOM_MAIN_MODE_AUTO, PX4_CUSTOM_SUB_MODE_AUTO_MISSION)  # HEARTBEAT
PX4_MAIN_SUB_MASK = 0xFFFF0000  # custom_mode's main and sub mode bytes
STATUSTEXT_CHUNK = 50  # characters of STATUSTEXT.text
MODE_TIMEOUT_S = 10.0  # how long to keep asking for AUTO.MISSION
MODE_CONFIRM_S = 1.0  # how long to wait for a HEARTBEAT showing it before asking again
WATCH_POLL_S = 0.5  # the watch checks ``give_up`` at least this often


class UploadError(Exception):
    """The vehicle rejected the mission or a command, the read-back differs, or the link failed."""


class UploadTimeout(UploadError):
    """The vehicle did not answer in time; the message says what was awaited."""


class WireItem(NamedTuple):
    """A mission item as carried by MISSION_ITEM_INT: params and z as float32, x and y as int32."""

    seq: int
    frame: int
    command: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float


@dataclass(frozen=True)
class UploadResult:
    """What was uploaded, to whom, and what was done after."""

    system_id: int
    component_id: int
    autopilot: str
    items: tuple[MissionItem, ...]
    verified: bool
    started: bool


class WatchEnd(Enum):
    """Why :meth:`GroundStation.watch` returned."""

    LANDED_AND_DISARMED = "landed and disarmed"  # armed, flown (``flown()``), then disarmed
    GIVEN_UP = "given up"  # the caller's ``give_up()`` said so
    WALL_CLOCK_LIMIT = "wall-clock limit reached"


@dataclass
class FlightWatch:
    """What a watched flight showed on the link."""

    end: WatchEnd
    items_reached: list[int] = field(default_factory=list)  # MISSION_ITEM_REACHED seqs, in arrival order
    statustexts: list[tuple[int, str]] = field(default_factory=list)  # (severity, text), chunks joined
    current_item: int | None = None  # the last MISSION_CURRENT seq
    interference: list[str] = field(default_factory=list)  # what changed on the vehicle that the caller did not ask

    @property
    def items_in_order(self) -> bool:
        """Every reached item after the one before it."""
        return all(a < b for a, b in zip(self.items_reached, self.items_reached[1:]))


def _float32(value: float, what: str) -> float:
    try:
        return struct.unpack("<f", struct.pack("<f", value))[0]
    except OverflowError:
        raise UploadError(f"{what} = {value!r} does not fit a float32") from None


def to_wire(item: MissionItem) -> WireItem:
    """Encode an item for MISSION_ITEM_INT: x/y scaled by 1e7 (global frames), 1e4 (local frames) or sent as is."""
    where = f"item {item.seq} ({command_name(item.command)})"
    scale = 1e7 if item.frame in GLOBAL_FRAMES else 1e4 if item.frame in LOCAL_FRAMES else 1.0
    xy = []
    for name, value in (("x", item.x), ("y", item.y)):
        if not math.isfinite(value) or not -2**31 <= round(value * scale) < 2**31:
            raise UploadError(f"{where}: {name} = {value!r} cannot be sent in MISSION_ITEM_INT")
        xy.append(round(value * scale))
    p = [_float32(getattr(item, f"param{i}"), f"{where}: param{i}") for i in range(1, 5)]
    return WireItem(item.seq, item.frame, item.command, item.autocontinue, *p, xy[0], xy[1],
                    _float32(item.z, f"{where}: z"))


def _describe(item: WireItem) -> str:
    return f"item {item.seq} ({command_name(item.command)}, frame {item.frame} {enum_name('MAV_FRAME', item.frame)})"


def _result(result: int) -> str:
    entry = mavlink.enums["MAV_MISSION_RESULT"].get(result)
    return f"{entry.name} ({entry.description.rstrip('.')})" if entry is not None else f"MAV_MISSION_RESULT {result}"


def _same(a: float, b: float, tolerance: float) -> bool:
    return abs(a - b) <= tolerance or (math.isnan(a) and math.isnan(b))


def _same_param(a: float, b: float, yaw: bool) -> bool:
    """Equal to float32 round-off after a unit conversion; yaw angles (degrees) modulo 360."""
    if yaw and math.isfinite(a) and math.isfinite(b):
        return _same((b - a + 180.0) % 360.0 - 180.0, 0.0, PARAM_RELATIVE_TOLERANCE * 360.0)
    return _same(a, b, PARAM_RELATIVE_TOLERANCE * max(1.0, abs(a)))


def compare_items(sent: Sequence[WireItem], read_back: Sequence[WireItem]) -> list[str]:
    """Differences between the uploaded items and the vehicle's copy, one string per differing item."""
    if len(read_back) != len(sent):
        return [f"the vehicle holds {len(read_back)} items, {len(sent)} were uploaded"]
    problems = []
    for a, b in zip(sent, read_back):
        diffs = [f"{name} {getattr(b, name)} instead of {getattr(a, name)}"
                 for name in ("command", "autocontinue") if getattr(a, name) != getattr(b, name)]
        if _FRAME_TWINS.get(a.frame, a.frame) != _FRAME_TWINS.get(b.frame, b.frame):
            diffs.append(f"frame {b.frame} instead of {a.frame}")
        diffs += [f"param{i} {getattr(b, f'param{i}')!r} instead of {getattr(a, f'param{i}')!r}"
                  for i in range(1, 5) if not _same_param(getattr(a, f"param{i}"), getattr(b, f"param{i}"),
                                                          yaw=i == 4 and a.command in YAW_PARAM4_COMMANDS)]
        for name, label in (("x", "latitude"), ("y", "longitude")):
            if abs(getattr(a, name) - getattr(b, name)) > 1:
                if a.frame in GLOBAL_FRAMES:
                    diffs.append(f"{label} {getattr(b, name) / 1e7:.7f} instead of {getattr(a, name) / 1e7:.7f}")
                else:
                    diffs.append(f"{name} {getattr(b, name)} instead of {getattr(a, name)}")
        if not _same(a.z, b.z, ALTITUDE_TOLERANCE_M):
            diffs.append(f"z {b.z:.3f} instead of {a.z:.3f}")
        if diffs:
            problems.append(f"{_describe(a)} reads back with {', '.join(diffs)}")
    return problems


class GroundStation:
    """A pymavlink connection to one vehicle (module docstring): our periodic heartbeat, filtering of what we hear,
    the mission and command protocols and a flight watch.  A context manager.

    ``url``: pymavlink's ``udpin:HOST:PORT``, ``udpout:HOST:PORT``, ``tcp:HOST:PORT`` or ``tcpin:HOST:PORT``.
    ``system``/``component`` are the vehicle's, 0 until :meth:`wait_for_autopilot` finds it (then only it is heard).
    """

    def __init__(self, url: str, system_id: int = GCS_SYSTEM_ID, component_id: int = GCS_COMPONENT_ID) -> None:
        if not url.startswith(CONNECTION_SCHEMES):
            raise UploadError(f"unsupported connection {url!r}: expected udpin:HOST:PORT, udpout:HOST:PORT, "
                              f"tcp:HOST:PORT or tcpin:HOST:PORT")
        try:
            self.conn = mavutil.mavlink_connection(url, source_system=system_id, source_component=component_id,
                                                   retries=0)
        except (OSError, ValueError) as exc:
            raise UploadError(f"cannot open {url}: {exc}") from None
        self.url = url
        self.mav = self.conn.mav
        self.system_id = system_id
        self.system = 0
        self.component = 0
        self.autopilot: int | None = None  # the vehicle's MAV_AUTOPILOT, from its heartbeat
        self._heartbeat_due = 0.0

    def __enter__(self) -> GroundStation:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self.conn.close()

    # ---------------------------------------------------------------------------------------------- receive
    def receive(self, types: set[str], timeout_s: float) -> Any:
        """The next message of one of ``types`` from the vehicle addressed to us (or broadcast), or None."""
        deadline = time.monotonic() + timeout_s
        while True:
            now = time.monotonic()
            if now >= self._heartbeat_due:
                self.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)
                self._heartbeat_due = now + HEARTBEAT_PERIOD_S
            if now >= deadline:
                return None
            msg = self.conn.recv_match(blocking=True, timeout=min(deadline - now, 0.1))
            if msg is None or msg.get_type() not in types:
                continue
            if self.system and (msg.get_srcSystem(), msg.get_srcComponent()) != (self.system, self.component):
                continue
            if getattr(msg, "target_system", 0) not in (0, self.system_id):
                continue
            return msg

    def wait_for_autopilot(self, timeout_s: float, target_system: int | None = None,
                           target_component: int = M.MAV_COMP_ID_AUTOPILOT1) -> Any:
        """The first HEARTBEAT of an autopilot (module docstring, 1.); from then on only it is heard."""
        deadline = time.monotonic() + timeout_s
        while (remaining := deadline - time.monotonic()) > 0:
            hb = self.receive({"HEARTBEAT"}, remaining)
            if hb is None:
                break
            if (hb.get_srcComponent() == target_component and hb.type != M.MAV_TYPE_GCS
                    and hb.autopilot != M.MAV_AUTOPILOT_INVALID
                    and target_system in (None, hb.get_srcSystem())):
                self.system, self.component, self.autopilot = hb.get_srcSystem(), hb.get_srcComponent(), hb.autopilot
                return hb
        who = (f"system {target_system} component {target_component}" if target_system
               else f"component {target_component}")
        raise UploadTimeout(f"no HEARTBEAT from an autopilot ({who}) on {self.url} within {timeout_s:g} s")

    # ----------------------------------------------------------------------------------------------- upload
    def _send_item(self, item: WireItem) -> None:
        self.mav.mission_item_int_send(self.system, self.component, item.seq, item.frame, item.command, 0,
                                       item.autocontinue, item.param1, item.param2, item.param3, item.param4,
                                       item.x, item.y, item.z, M.MAV_MISSION_TYPE_MISSION)

    def upload(self, items: Sequence[WireItem], retry_timeout_s: float = RETRY_TIMEOUT_S) -> None:
        """The mission protocol's upload (module docstring, 2.); raises UploadError unless the vehicle accepts."""
        count = len(items)
        self.mav.mission_count_send(self.system, self.component, count, M.MAV_MISSION_TYPE_MISSION)
        count_sends, silent, last_sent = 1, 0, None
        sent: set[int] = set()
        while True:
            msg = self.receive({"MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"}, retry_timeout_s)
            if msg is None:
                if last_sent is None:
                    if count_sends > RETRIES:
                        raise UploadTimeout(f"no MISSION_REQUEST_INT answering MISSION_COUNT ({count} items), sent "
                                            f"{count_sends} times {retry_timeout_s:g} s apart")
                    self.mav.mission_count_send(self.system, self.component, count, M.MAV_MISSION_TYPE_MISSION)
                    count_sends += 1
                else:
                    silent += 1
                    if silent > RETRIES:
                        raise UploadTimeout(f"no MISSION_REQUEST_INT or MISSION_ACK after {_describe(last_sent)} "
                                            f"for {silent * retry_timeout_s:g} s")
                continue
            if msg.mission_type != M.MAV_MISSION_TYPE_MISSION:
                continue
            if msg.get_type() == "MISSION_ACK":
                if msg.type != M.MAV_MISSION_ACCEPTED:
                    where = _describe(last_sent) if last_sent else f"MISSION_COUNT ({count} items)"
                    raise UploadError(f"vehicle rejected the mission at {where}: {_result(msg.type)}")
                if len(sent) < count:
                    raise UploadError(f"vehicle accepted the mission after only {len(sent)} of {count} items")
                return
            if not 0 <= msg.seq < count:
                raise UploadError(f"vehicle requested item {msg.seq} of a {count}-item mission")
            last_sent = items[msg.seq]
            self._send_item(last_sent)
            sent.add(msg.seq)
            silent = 0

    # --------------------------------------------------------------------------------------------- download
    def _await_answer(self, kind: str, timeout_s: float, resend: Callable[[], None], awaited: str,
                      seq: int | None = None) -> Any:
        """The vehicle's next ``kind`` message of the mission (with ``seq``), resending the request every
        ``timeout_s``.  Out-of-sequence items and ACCEPTED acks are dropped; an error ack ends the read-back."""
        for _ in range(RETRIES + 1):
            resend()
            deadline = time.monotonic() + timeout_s
            while (remaining := deadline - time.monotonic()) > 0:
                msg = self.receive({kind, "MISSION_ACK"}, remaining)
                if msg is None or msg.mission_type != M.MAV_MISSION_TYPE_MISSION:
                    continue
                if msg.get_type() == kind:
                    if seq is None or msg.seq == seq:
                        return msg
                elif msg.type != M.MAV_MISSION_ACCEPTED:
                    raise UploadError(f"vehicle refused the read-back ({awaited}): {_result(msg.type)}")
        raise UploadTimeout(f"no {awaited} (asked {RETRIES + 1} times {timeout_s:g} s apart)")

    def download(self, retry_timeout_s: float = RETRY_TIMEOUT_S) -> list[WireItem]:
        """The vehicle's mission, read back (module docstring, 3.)."""
        reply = self._await_answer("MISSION_COUNT", retry_timeout_s,
                                   lambda: self.mav.mission_request_list_send(self.system, self.component,
                                                                              M.MAV_MISSION_TYPE_MISSION),
                                   "MISSION_COUNT answering MISSION_REQUEST_LIST")
        items: list[WireItem] = []
        for seq in range(reply.count):
            msg = self._await_answer("MISSION_ITEM_INT", min(ITEM_RETRY_TIMEOUT_S, retry_timeout_s),
                                     lambda: self.mav.mission_request_int_send(self.system, self.component, seq,
                                                                               M.MAV_MISSION_TYPE_MISSION),
                                     f"MISSION_ITEM_INT {seq} answering MISSION_REQUEST_INT", seq)
            items.append(WireItem(msg.seq, msg.frame, msg.command, msg.autocontinue, msg.param1, msg.param2,
                                  msg.param3, msg.param4, msg.x, msg.y, msg.z))
        self.mav.mission_ack_send(self.system, self.component, M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_TYPE_MISSION)
        return items

    # --------------------------------------------------------------------------------------------- commands
    def command(self, command: int, params: Sequence[float], accept_unsupported: bool = False,
                tries: int = COMMAND_TRIES) -> int:
        """COMMAND_LONG until its COMMAND_ACK, ``tries`` times COMMAND_RETRY_S apart; the MAV_RESULT (ACCEPTED, or
        UNSUPPORTED if accepted).  Raises UploadError on any other result, UploadTimeout without an answer."""
        name = command_name(command)
        values = list(params) + [0.0] * (7 - len(params))
        for confirmation in range(tries):
            self.mav.command_long_send(self.system, self.component, command, confirmation, *values)
            deadline = time.monotonic() + COMMAND_RETRY_S
            while (remaining := deadline - time.monotonic()) > 0:
                ack = self.receive({"COMMAND_ACK"}, remaining)
                if ack is None or ack.command != command:
                    continue
                if ack.result == M.MAV_RESULT_IN_PROGRESS:
                    deadline = time.monotonic() + COMMAND_RETRY_S
                elif ack.result == M.MAV_RESULT_ACCEPTED or (
                        accept_unsupported and ack.result == M.MAV_RESULT_UNSUPPORTED):
                    return ack.result
                else:
                    raise UploadError(f"vehicle rejected {name}: {enum_name('MAV_RESULT', ack.result)}")
        raise UploadTimeout(f"no COMMAND_ACK for {name} after {tries} tries {COMMAND_RETRY_S:g} s apart")

    def arm(self, tries: int = COMMAND_TRIES) -> None:
        """COMPONENT_ARM_DISARM p1 = 1, until accepted."""
        self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, [1], tries=tries)

    def set_px4_mode(self, main: int, sub: int, armed: bool = True, tries: int = COMMAND_TRIES) -> int:
        """DO_SET_MODE to PX4 custom mode (main, sub), until acknowledged; ACCEPTED or UNSUPPORTED."""
        return self.command(M.MAV_CMD_DO_SET_MODE, [mode_flags(armed), main, sub], accept_unsupported=True,
                            tries=tries)

    def restart_mission(self) -> None:
        """MISSION_SET_CURRENT 0 until the vehicle's MISSION_CURRENT says 0 (COMMAND_TRIES tries)."""
        for _ in range(COMMAND_TRIES):
            self.mav.mission_set_current_send(self.system, self.component, 0)
            deadline = time.monotonic() + COMMAND_RETRY_S
            while (remaining := deadline - time.monotonic()) > 0:
                msg = self.receive({"MISSION_CURRENT"}, remaining)
                if msg is not None and msg.seq == 0:
                    return
        raise UploadTimeout(f"no MISSION_CURRENT 0 after {COMMAND_TRIES} MISSION_SET_CURRENT "
                            f"{COMMAND_RETRY_S:g} s apart")

    def enter_mission_mode(self) -> bool:
        """DO_SET_MODE AUTO.MISSION until the HEARTBEAT shows it (module docstring, 4.); False if UNSUPPORTED."""
        deadline = time.monotonic() + MODE_TIMEOUT_S
        shown = None
        while time.monotonic() < deadline:
            result = self.set_px4_mode(PX4_CUSTOM_MAIN_MODE_AUTO, PX4_CUSTOM_SUB_MODE_AUTO_MISSION)
            if result == M.MAV_RESULT_UNSUPPORTED:
                return False
            confirm = time.monotonic() + MODE_CONFIRM_S
            while (remaining := confirm - time.monotonic()) > 0:
                hb = self.receive({"HEARTBEAT"}, remaining)
                if hb is not None:
                    shown = hb.custom_mode
                    if shown & PX4_MAIN_SUB_MASK == PX4_AUTO_MISSION:
                        return True
        last = "no HEARTBEAT" if shown is None else f"HEARTBEAT custom_mode {shown:#010x}"
        raise UploadTimeout(f"the vehicle acknowledged DO_SET_MODE AUTO.MISSION but did not enter it within "
                            f"{MODE_TIMEOUT_S:g} s ({last})")

    def arm_and_start(self, count: int, log: Callable[[str], None] = print) -> None:
        """Restart, arm and start a mission of ``count`` items (module docstring, 4.)."""
        self.restart_mission()
        self.arm()
        log("armed")
        if self.autopilot == M.MAV_AUTOPILOT_PX4:
            if self.enter_mission_mode():
                log("mission started (DO_SET_MODE AUTO.MISSION)")
                return
            log("DO_SET_MODE unsupported, trying MISSION_START")
        self.command(M.MAV_CMD_MISSION_START, [0, max(count - 1, 0)])
        log("mission started (MISSION_START)")

    # ------------------------------------------------------------------------------------------------ mission
    def upload_mission(self, mission: Mission, timeout_s: float = 10.0, verify: bool = True,
                       arm_and_start: bool = False, target_system: int | None = None,
                       target_component: int = M.MAV_COMP_ID_AUTOPILOT1, log: Callable[[str], None] = print, *,
                       skip_home: bool = True, retry_timeout_s: float = RETRY_TIMEOUT_S) -> UploadResult:
        """Upload ``mission`` to the first autopilot heard (module docstring, 1. to 4.).

        ``timeout_s`` bounds the wait for the autopilot's heartbeat; the protocol's own waits use
        ``retry_timeout_s``.  ``skip_home`` drops the home line as QGroundControl does for PX4; False sends it as
        item 0 as MAVProxy does.  Raises UploadError (UploadTimeout for timeouts)."""
        items = mission.items_for_upload(skip_home)
        wire = [to_wire(item) for item in items]
        try:
            log(f"waiting for an autopilot heartbeat on {self.url}")
            hb = self.wait_for_autopilot(timeout_s, target_system, target_component)
            autopilot = enum_name("MAV_AUTOPILOT", hb.autopilot)
            log(f"system {self.system} component {self.component}: {autopilot}; uploading {len(wire)} items")
            self.upload(wire, retry_timeout_s)
            log("the vehicle accepted the mission")
            if verify:
                read_back, sent = self.download(retry_timeout_s), wire
                if len(items) > len(mission.items) and len(read_back) == len(wire) - 1:
                    sent = wire[1:]
                    log("the vehicle dropped the home line (item 0) and keeps its own home")
                problems = compare_items(sent, read_back)
                if problems:
                    raise UploadError("verification failed: " + "; ".join(problems))
                log(f"read back and verified {len(wire)} items")
            if arm_and_start:
                self.arm_and_start(len(wire), log)
        except OSError as exc:
            raise UploadError(f"link {self.url} failed: {exc}") from None
        return UploadResult(self.system, self.component, autopilot, tuple(items), verify, arm_and_start)

    # -------------------------------------------------------------------------------------------------- watch
    def watch(self, flown: Callable[[], bool], give_up: Callable[[], bool] = lambda: False,
              on_current: Callable[[int], None] = lambda seq: None, wall_limit_s: float = 3600.0, *,
              mode: int | None = None, mission_count: int | None = None,
              on_statustext: Callable[[int, str], None] = lambda severity, text: None) -> FlightWatch:
        """Follow a flight until the vehicle, armed once and ``flown()``, is disarmed; or ``give_up()``, asked at
        least every WATCH_POLL_S, or ``wall_limit_s`` of wall time.  ``on_current`` gets each MISSION_CURRENT
        seq, ``on_statustext`` each whole STATUSTEXT.

        What the caller did not ask for goes into ``FlightWatch.interference`` (each kind once): with ``mode`` (the
        HEARTBEAT custom_mode the caller set), another main/sub mode while armed, once ``mode`` has been shown;
        with ``mission_count`` (the items the caller uploaded), a MISSION_CURRENT total other than it (another
        mission uploaded), and a MISSION_CURRENT seq that goes back (the mission restarted or replaced)."""
        report = FlightWatch(WatchEnd.WALL_CLOCK_LIMIT)
        chunks: dict[int, int] = {}  # STATUSTEXT id -> index in report.statustexts
        armed_seen = mode_seen = False
        deadline = time.monotonic() + wall_limit_s

        def interfered(text: str) -> None:
            if text not in report.interference:
                report.interference.append(text)

        while time.monotonic() < deadline:
            if give_up():
                report.end = WatchEnd.GIVEN_UP
                return report
            msg = self.receive({"HEARTBEAT", "MISSION_CURRENT", "MISSION_ITEM_REACHED", "STATUSTEXT"}, WATCH_POLL_S)
            if msg is None:
                continue
            kind = msg.get_type()
            if kind == "MISSION_CURRENT":
                total = getattr(msg, "total", 0)
                if mission_count is not None and total and total != mission_count:
                    interfered(f"mission replaced: the vehicle has {total} items, {mission_count} were uploaded")
                if report.current_item is not None and msg.seq < report.current_item:
                    interfered(f"mission restarted: current item went from {report.current_item} to {msg.seq}")
                report.current_item = msg.seq
                on_current(msg.seq)
            elif kind == "MISSION_ITEM_REACHED":
                report.items_reached.append(msg.seq)
            elif kind == "STATUSTEXT":
                whole = _add_statustext(report.statustexts, chunks, msg)
                if whole is not None:
                    on_statustext(*whole)
            elif kind == "HEARTBEAT" and msg.type != M.MAV_TYPE_GCS:
                armed = bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
                armed_seen |= armed
                if mode is not None and armed:
                    shown = msg.custom_mode & PX4_MAIN_SUB_MASK
                    if shown == mode & PX4_MAIN_SUB_MASK:
                        mode_seen = True
                    elif mode_seen:
                        interfered(f"mode changed to {px4_mode_name(msg.custom_mode)}")
                if armed_seen and not armed and flown():
                    report.end = WatchEnd.LANDED_AND_DISARMED
                    return report
        return report


def _add_statustext(texts: list[tuple[int, str]], chunks: dict[int, int], msg: Any) -> tuple[int, str] | None:
    """Append a STATUSTEXT, or join a chunk (same non-zero id) to the text it continues; returns the text once it
    is whole (a chunked text ends with a chunk shorter than the 50-character field), else None."""
    text_id = getattr(msg, "id", 0)
    if text_id and text_id in chunks:
        severity, text = texts[chunks[text_id]]
        texts[chunks[text_id]] = (severity, text + msg.text)
    else:
        if text_id:
            chunks[text_id] = len(texts)
        texts.append((msg.severity, msg.text))
    if text_id and len(msg.text) >= STATUSTEXT_CHUNK:
        return None
    return texts[chunks[text_id]] if text_id else texts[-1]


def upload_mission(connection_url: str, mission: Mission, timeout_s: float = 10.0, verify: bool = True,
                   arm_and_start: bool = False, target_system: int | None = None,
                   target_component: int = M.MAV_COMP_ID_AUTOPILOT1, log: Callable[[str], None] = print, *,
                   skip_home: bool = True, retry_timeout_s: float = RETRY_TIMEOUT_S) -> UploadResult:
    """:meth:`GroundStation.upload_mission` on a station opened on ``connection_url`` for this upload only."""
    with GroundStation(connection_url) as station:
        return station.upload_mission(mission, timeout_s, verify, arm_and_start, target_system, target_component,
                                      log, skip_home=skip_home, retry_timeout_s=retry_timeout_s)
