"""MAVLink's names, for both sides: pymavlink's common dialect (MAVLink 2) and PX4's custom modes.

Every MAVLink number in the project is written by its name: ``mavlink.MAV_CMD_NAV_WAYPOINT``,
``mavlink.MAV_MODE_FLAG_SAFETY_ARMED``, ``mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION``.  PX4's custom modes are
not MAVLink enums; their values are PX4's ``px4_custom_mode.h`` (HEARTBEAT custom_mode = main << 16 | sub << 24).
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

FORCE_ARM_DISARM = 21196  # COMPONENT_ARM_DISARM param2: arm or disarm whatever the checks say (MAVLink)

# px4_custom_mode.h: main modes and the AUTO sub-modes
PX4_CUSTOM_MAIN_MODE_POSCTL = 3
PX4_CUSTOM_MAIN_MODE_AUTO = 4
PX4_CUSTOM_SUB_MODE_AUTO_READY = 1
PX4_CUSTOM_SUB_MODE_AUTO_TAKEOFF = 2
PX4_CUSTOM_SUB_MODE_AUTO_LOITER = 3
PX4_CUSTOM_SUB_MODE_AUTO_MISSION = 4
PX4_CUSTOM_SUB_MODE_AUTO_RTL = 5
PX4_CUSTOM_SUB_MODE_AUTO_LAND = 6


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """HEARTBEAT custom_mode of a PX4 (main, sub) mode."""
    return main << 16 | sub << 24


PX4_MAIN_MODE_NAMES = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED"}
PX4_AUTO_SUB_MODE_NAMES = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND"}


def px4_mode_name(custom_mode: int) -> str:
    """PX4's name of a HEARTBEAT custom_mode ("AUTO.MISSION"; px4_custom_mode.h), or its hex value."""
    main, sub = custom_mode >> 16 & 0xFF, custom_mode >> 24 & 0xFF
    name = PX4_MAIN_MODE_NAMES.get(main)
    if name is None:
        return f"custom_mode {custom_mode:#010x}"
    if main == PX4_CUSTOM_MAIN_MODE_AUTO:
        return f"{name}.{PX4_AUTO_SUB_MODE_NAMES.get(sub, sub)}"
    return name


def mode_flags(armed: bool) -> int:
    """The base_mode / DO_SET_MODE param1 flags of a PX4 custom mode: custom mode enabled, safety armed if armed."""
    return mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)


def parse_datagram(parser: mavlink.MAVLink, data: bytes) -> list[mavlink.MAVLink_message]:
    """The messages of one datagram, read by ``parser`` (as its ``parse_buffer``).

    The usual datagram, one whole unsigned MAVLink 2 frame with nothing left in the parser from before, goes straight
    to pymavlink's ``decode`` (the byte-stream parser around it costs a third of the time); anything else, and a
    frame ``decode`` refuses, through ``parse_buffer``, which reports it as it always does (BAD_DATA with robust
    parsing)."""
    if len(data) >= 12 and data[0] == mavlink.PROTOCOL_MARKER_V2 and data[2] == 0 and len(data) == data[1] + 12 \
            and not parser.buf_len():
        try:
            return [parser.decode(bytearray(data))]
        except mavlink.MAVError:
            pass
    return parser.parse_buffer(data) or []


def enum_name(enum: str, value: int) -> str:
    """The MAVLink name of ``value`` in ``enum`` ("MAV_RESULT_DENIED"), or "ENUM value" if it has none."""
    entry = mavlink.enums[enum].get(value)
    return entry.name if entry is not None else f"{enum} {value}"
