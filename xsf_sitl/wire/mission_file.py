"""Mission files: QGroundControl's plain-text ``.waypoints`` (QGC WPL 100/110) and its JSON ``.plan``.

Both formats are read into the same plain list of :class:`MissionItem` (the fields of MAVLink's MISSION_ITEM_INT,
with x/y in degrees for global frames and z in metres), plus the home position as a separate item.

``.waypoints`` (MAVLink developer guide, "File Formats"; QGroundControl's and MAVProxy's text format)
    Line 1 ``QGC WPL 110`` (or ``100``); then one item per line, 12 tab-separated fields
    ``seq current frame command param1 param2 param3 param4 x/lat y/lon z/alt autocontinue``.
    Item 0 is the home position (QGroundControl writes frame 0, current 1, command 16, altitude AMSL);
    QGroundControl does not upload it to PX4, which keeps its own home, while MAVProxy's ``wp load`` sends it as
    written (see :meth:`Mission.items_for_upload`).

``.plan`` (QGroundControl's JSON plan, mission ``version`` 2)
    ``{"fileType": "Plan", "mission": {"plannedHomePosition": [lat, lon, alt], "items": [...]}, ...}`` with
    each item ``{"type": "SimpleItem", "command", "frame", "params": [7 numbers, null for NaN],
    "autoContinue", "doJumpId", ...}``.  Items are numbered from 1 here, as in a ``.waypoints`` file, so
    both formats give identical items.  Complex items (surveys, structure scans) are not supported.

Errors are one :class:`MissionFileError` naming the file, the line (``.waypoints``) or item index (``.plan``)
and the reason.  Frame and command numbers are not checked against MAVLink's enums (the vehicle decides), but a
NaN latitude/longitude on a NAV command (16..95) is an error: MISSION_ITEM_INT carries them as integers.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, fields, replace
from pathlib import Path

from .. import find_shipped
from .mavlink import mavlink

WPL_HEADERS = ("QGC WPL 110", "QGC WPL 100")
WPL_FIELDS = ("seq", "current", "frame", "command", "param1", "param2", "param3", "param4", "x", "y", "z",
              "autocontinue")
_WPL_INT_FIELDS = {"seq": 65535, "current": 1, "frame": 255, "command": 65535, "autocontinue": 1}

# MAVLink's NAV command range (NAV_WAYPOINT .. NAV_LAST): items that carry a position
NAV_COMMANDS_FIRST, NAV_COMMANDS_LAST = mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LAST
# QGroundControl's AltitudeMode of each global frame (GLOBAL, GLOBAL_RELATIVE_ALT, GLOBAL_TERRAIN_ALT and their
# _INT twins): 2 AMSL, 1 relative to home, 4 terrain frame.
_QGC_ALTITUDE_MODE = {
    mavlink.MAV_FRAME_GLOBAL: 2, mavlink.MAV_FRAME_GLOBAL_INT: 2,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT: 1, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: 1,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT: 4, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: 4,
}
GLOBAL_FRAMES = frozenset(_QGC_ALTITUDE_MODE)
# frames with altitudes relative to home: GLOBAL_RELATIVE_ALT and its _INT twin alike
RELATIVE_ALT_FRAMES = frozenset({mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
QGC_DEFAULT_CRUISE_SPEED_M_S = 15.0
QGC_DEFAULT_HOVER_SPEED_M_S = 5.0


class MissionFileError(ValueError):
    """A mission file that cannot be read; the message names the file, the line or item, and the reason."""


@dataclass(frozen=True, eq=False)
class MissionItem:
    """One mission item as in MISSION_ITEM_INT, with x/y in degrees for global frames (metres for local ones).

    Equality treats NaN parameters as equal (a NaN yaw means "unchanged" and survives a round trip).
    """

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: float
    y: float
    z: float

    def _key(self) -> tuple[object, ...]:
        values = (getattr(self, f.name) for f in fields(self))
        return tuple("NaN" if isinstance(v, float) and math.isnan(v) else v for v in values)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, MissionItem):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())


@dataclass(frozen=True)
class Mission:
    """The items of a mission file (numbered from 1, as after a home line) and its home position (item 0)."""

    items: tuple[MissionItem, ...]
    home: MissionItem | None
    source: str

    def items_for_upload(self, skip_home: bool = True) -> list[MissionItem]:
        """The items to send, numbered from 0: without the home line (QGroundControl to PX4) or with it first."""
        chosen = list(self.items) if skip_home or self.home is None else [self.home, *self.items]
        return [replace(item, seq=i) for i, item in enumerate(chosen)]


def home_item(latitude_deg: float, longitude_deg: float, altitude_m: float) -> MissionItem:
    """The home line QGroundControl writes: item 0, frame GLOBAL (altitude AMSL), current, NAV_WAYPOINT."""
    return MissionItem(0, mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_NAV_WAYPOINT, 1, 1, 0.0, 0.0, 0.0, 0.0,
                       latitude_deg, longitude_deg, altitude_m)


def command_name(command: int) -> str:
    """MAVLink's name of a MAV_CMD number, or ``MAV_CMD <number>`` for one MAVLink does not define."""
    entry = mavlink.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None and not entry.name.endswith("_ENUM_END") else f"MAV_CMD {command}"


def _check_nav_position(item: MissionItem) -> str | None:
    """The reason an item cannot be sent, or None."""
    if NAV_COMMANDS_FIRST <= item.command <= NAV_COMMANDS_LAST and (math.isnan(item.x) or math.isnan(item.y)):
        return f"NaN latitude/longitude (x/y) on NAV command {item.command} ({command_name(item.command)})"
    return None


# --------------------------------------------------------------------------------------------------------- load
MISSION_SUFFIXES = (".plan", ".waypoints")  # a shipped mission's name means its .plan, failing that its .waypoints


def find_mission(name_or_path: str | os.PathLike[str]) -> Path:
    """The mission file a user names (``fly``, ``compare``, ``upload``): a path is that path; a bare name that is
    not an existing file is a shipped mission, ``urban_square`` (its ``.plan``, else its ``.waypoints``) or
    ``urban_square.waypoints``.  An unknown name is a MissionFileError listing the shipped missions (see
    :func:`xsf_sitl.find_shipped`)."""
    return find_shipped(name_or_path, "missions", MISSION_SUFFIXES, MissionFileError)


def load_mission(path: str | os.PathLike[str]) -> Mission:
    """Read a ``.waypoints`` or ``.plan`` file, chosen by its content (a JSON object or a QGC WPL header) or,
    failing that, by its extension."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise MissionFileError(f"{source}: cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise MissionFileError(f"{source}: not a text file (not UTF-8)") from None
    if text.lstrip().startswith("{") or (Path(path).suffix.lower() == ".plan" and not text.startswith("QGC WPL")):
        return _parse_plan(text, source)
    return _parse_waypoints(text, source)


def _parse_waypoints(text: str, source: str) -> Mission:
    lines = text.splitlines()
    header = lines[0].strip() if lines else ""
    if header not in WPL_HEADERS:
        found = repr(header) if header else "an empty first line"
        raise MissionFileError(f"{source}:1: bad header: expected 'QGC WPL 110' (or 'QGC WPL 100'), found {found}")
    parsed: list[MissionItem] = []
    for lineno, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        parsed.append(_parse_waypoint_line(line, f"{source}:{lineno}", expected_seq=len(parsed)))
    if len(parsed) < 2:
        what = "no items" if not parsed else "only the home line (item 0)"
        raise MissionFileError(f"{source}: empty mission: {what} after the header")
    return Mission(items=tuple(parsed[1:]), home=parsed[0], source=source)


def _parse_waypoint_line(line: str, where: str, expected_seq: int) -> MissionItem:
    parts = line.split()
    if len(parts) != len(WPL_FIELDS):
        raise MissionFileError(f"{where}: wrong column count: {len(parts)} fields, expected {len(WPL_FIELDS)} "
                               f"({' '.join(WPL_FIELDS)})")
    values: dict[str, int | float] = {}
    for name, raw in zip(WPL_FIELDS, parts):
        if name in _WPL_INT_FIELDS:
            try:
                number: int | float = int(raw)
            except ValueError:
                raise MissionFileError(f"{where}: field {name} is not an integer: {raw!r}") from None
            if not 0 <= number <= _WPL_INT_FIELDS[name]:
                raise MissionFileError(f"{where}: field {name} = {number} is out of range "
                                       f"0..{_WPL_INT_FIELDS[name]}")
        else:
            try:
                number = float(raw)
            except ValueError:
                raise MissionFileError(f"{where}: field {name} is not a number: {raw!r}") from None
        values[name] = number
    if values["seq"] != expected_seq:
        raise MissionFileError(f"{where}: seq out of order: {values['seq']}, expected {expected_seq}")
    item = MissionItem(**values)  # type: ignore[arg-type]
    reason = _check_nav_position(item)
    if reason:
        raise MissionFileError(f"{where}: {reason}")
    return item


def _parse_plan(text: str, source: str) -> Mission:
    try:
        document = json.loads(text)
    except json.JSONDecodeError as exc:
        raise MissionFileError(f"{source}:{exc.lineno}: JSON syntax error: {exc.msg} (column {exc.colno})") from None
    if not isinstance(document, dict):
        raise MissionFileError(f"{source}: not a QGroundControl plan: the JSON is not an object")
    if "fileType" not in document:
        raise MissionFileError(f"{source}: missing key 'fileType' (a QGroundControl plan has \"fileType\": \"Plan\")")
    if document["fileType"] != "Plan":
        raise MissionFileError(f"{source}: not a QGroundControl plan: fileType is {document['fileType']!r}, "
                               f"expected 'Plan'")
    mission = document.get("mission")
    if not isinstance(mission, dict):
        raise MissionFileError(f"{source}: " + ("missing key 'mission'" if mission is None
                                                else "'mission' is not an object"))
    for key in ("plannedHomePosition", "items"):
        if key not in mission:
            raise MissionFileError(f"{source}: mission: missing key {key!r}")
    home = _json_numbers(mission["plannedHomePosition"], 3, f"{source}: mission.plannedHomePosition")
    raw_items = mission["items"]
    if not isinstance(raw_items, list):
        raise MissionFileError(f"{source}: mission.items is not a list")
    if not raw_items:
        raise MissionFileError(f"{source}: empty mission: mission.items is empty")
    items = tuple(_parse_plan_item(raw, index, f"{source}: mission.items[{index}]")
                  for index, raw in enumerate(raw_items))
    return Mission(items=items, home=home_item(*home), source=source)


def _parse_plan_item(raw: object, index: int, where: str) -> MissionItem:
    if not isinstance(raw, dict):
        raise MissionFileError(f"{where}: not an object")
    for key in ("type", "command", "frame", "params", "autoContinue"):
        if key not in raw:
            raise MissionFileError(f"{where}: missing key {key!r}")
    if raw["type"] != "SimpleItem":
        raise MissionFileError(f"{where}: unsupported item type {raw['type']!r} (only 'SimpleItem')")
    command = _json_int(raw["command"], 65535, f"{where}: command")
    frame = _json_int(raw["frame"], 255, f"{where}: frame")
    if not isinstance(raw["autoContinue"], bool):
        raise MissionFileError(f"{where}: autoContinue is not true/false: {raw['autoContinue']!r}")
    p = _json_numbers(raw["params"], 7, f"{where}: params")
    item = MissionItem(index + 1, frame, command, 0, int(raw["autoContinue"]), *p)
    reason = _check_nav_position(item)
    if reason:
        raise MissionFileError(f"{where}: {reason}")
    return item


def _json_int(value: object, maximum: int, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= maximum:
        raise MissionFileError(f"{where}: expected an integer 0..{maximum}, found {value!r}")
    return value


def _json_numbers(value: object, count: int, where: str) -> list[float]:
    """A list of ``count`` numbers, null read as NaN (QGroundControl writes NaN as null)."""
    ok = isinstance(value, list) and len(value) == count and all(
        v is None or (isinstance(v, (int, float)) and not isinstance(v, bool)) for v in value)
    if not ok:
        raise MissionFileError(f"{where}: expected a list of {count} numbers (null for NaN), found {value!r}")
    return [math.nan if v is None else float(v) for v in value]  # type: ignore[union-attr]


# --------------------------------------------------------------------------------------------------------- save
def _wpl_number(value: float) -> str:
    """Integral values without a decimal point, as QGroundControl writes them; others exactly (shortest repr)."""
    if math.isfinite(value) and value == int(value) and abs(value) < 1e15:
        return str(int(value))
    return repr(float(value))


def _json_number(value: float) -> float | int | None:
    if math.isnan(value):
        return None
    return int(value) if math.isfinite(value) and value == int(value) and abs(value) < 1e15 else value


def save_waypoints(mission: Mission, path: str | os.PathLike[str]) -> None:
    """Write ``QGC WPL 110``: the home line as item 0, then the items numbered from 1, tab-separated."""
    if mission.home is None:
        raise MissionFileError(f"{path}: a .waypoints file needs a home position (item 0); the mission has none")
    lines = ["QGC WPL 110"]
    for item in mission.items_for_upload(skip_home=False):
        lines.append("\t".join([str(item.seq), str(item.current), str(item.frame), str(item.command),
                                *(_wpl_number(v) for v in (item.param1, item.param2, item.param3, item.param4,
                                                           item.x, item.y, item.z)),
                                str(item.autocontinue)]))
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")


def save_plan(mission: Mission, path: str | os.PathLike[str], *, hover_speed_m_s: float | None = None,
              cruise_speed_m_s: float = QGC_DEFAULT_CRUISE_SPEED_M_S) -> None:
    """Write a QGroundControl plan (PX4 firmware, multirotor), keys sorted and indented as QGroundControl does.

    ``hover_speed_m_s`` (QGroundControl's planning speed for multirotors) defaults to the speed of the mission's
    first DO_CHANGE_SPEED, or QGroundControl's 5 m/s; ``cruise_speed_m_s`` is QGroundControl's fixed-wing one.
    """
    if mission.home is None:
        raise MissionFileError(f"{path}: a .plan file needs a home position (plannedHomePosition); "
                               f"the mission has none")
    if hover_speed_m_s is None:
        speeds = [i.param2 for i in mission.items if i.command == mavlink.MAV_CMD_DO_CHANGE_SPEED and i.param2 > 0]
        hover_speed_m_s = speeds[0] if speeds else QGC_DEFAULT_HOVER_SPEED_M_S
    items = []
    for jump_id, item in enumerate(mission.items, start=1):
        entry: dict[str, object] = {
            "type": "SimpleItem", "autoContinue": bool(item.autocontinue), "command": item.command,
            "doJumpId": jump_id, "frame": item.frame,
            "params": [_json_number(v) for v in (item.param1, item.param2, item.param3, item.param4,
                                                 item.x, item.y, item.z)],
        }
        if item.frame in _QGC_ALTITUDE_MODE:
            entry.update(AMSLAltAboveTerrain=None, Altitude=_json_number(item.z),
                         AltitudeMode=_QGC_ALTITUDE_MODE[item.frame])
        items.append(entry)
    home = mission.home
    document = {
        "fileType": "Plan", "groundStation": "QGroundControl", "version": 1,
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "rallyPoints": {"points": [], "version": 2},
        "mission": {
            "cruiseSpeed": _json_number(cruise_speed_m_s), "hoverSpeed": _json_number(hover_speed_m_s),
            "firmwareType": mavlink.MAV_AUTOPILOT_PX4, "vehicleType": mavlink.MAV_TYPE_QUADROTOR,
            "globalPlanAltitudeMode": 1, "version": 2,
            "plannedHomePosition": [_json_number(home.x), _json_number(home.y), _json_number(home.z)],
            "items": items,
        },
    }
    Path(path).write_text(json.dumps(document, indent=4, sort_keys=True) + "\n", encoding="utf-8")
