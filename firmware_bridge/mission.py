"""The vehicle's mission store: validation of uploaded items, atomic replacement, current item.

Items are :class:`xsf_sitl.wire.mission_file.MissionItem` (lat/lon in degrees, altitude in metres relative to
home for frames GLOBAL_RELATIVE_ALT and its _INT twin).  An upload that fails validation gets its
MAV_MISSION_RESULT and leaves the previous mission intact.
"""

from __future__ import annotations

import math
from typing import Sequence

from xsf_sitl.wire.mavlink import mavlink
from xsf_sitl.wire.mission_file import RELATIVE_ALT_FRAMES, MissionItem

M = mavlink
NAV_COMMANDS = {M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_NAV_LAND,
                M.MAV_CMD_NAV_TAKEOFF}
# NAV_DELAY: MAVSDK's loiter_time_s, wait param1 s where the vehicle is
SUPPORTED_COMMANDS = NAV_COMMANDS | {M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_CMD_NAV_DELAY}
# GLOBAL_RELATIVE_ALT and its _INT twin alike; MISSION for items without a position
POSITION_FRAMES = RELATIVE_ALT_FRAMES
MAX_ITEMS = 500


def validate_items(items: Sequence[MissionItem]) -> tuple[int, int | None]:
    """(MAV_MISSION_RESULT, index of the offending item or None) for a whole mission."""
    if len(items) > MAX_ITEMS:
        return M.MAV_MISSION_NO_SPACE, None
    for i, item in enumerate(items):
        if item.command not in SUPPORTED_COMMANDS:
            return M.MAV_MISSION_UNSUPPORTED, i
        needs_position = item.command in NAV_COMMANDS and item.command != M.MAV_CMD_NAV_RETURN_TO_LAUNCH
        if needs_position:
            if item.frame not in POSITION_FRAMES:
                return M.MAV_MISSION_UNSUPPORTED_FRAME, i
            # a take-off or landing without a position means "here": allowed as NaN / 0
            allow_here = item.command in (M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND)
            if not _valid_coordinate(item.x, 90.0, allow_here):
                return M.MAV_MISSION_INVALID_PARAM5_X, i
            if not _valid_coordinate(item.y, 180.0, allow_here):
                return M.MAV_MISSION_INVALID_PARAM6_Y, i
            if not math.isfinite(item.z) or abs(item.z) > 10_000.0:
                return M.MAV_MISSION_INVALID_PARAM7, i
        elif item.frame not in POSITION_FRAMES | {M.MAV_FRAME_MISSION}:
            return M.MAV_MISSION_UNSUPPORTED_FRAME, i
        if item.command == M.MAV_CMD_NAV_DELAY and not (math.isfinite(item.param1) and item.param1 >= 0.0):
            return M.MAV_MISSION_ERROR, i
        if item.command == M.MAV_CMD_DO_CHANGE_SPEED and not (math.isfinite(item.param2) and item.param2 >= -2.0):
            return M.MAV_MISSION_ERROR, i
    return M.MAV_MISSION_ACCEPTED, None


def _valid_coordinate(value: float, limit: float, allow_here: bool) -> bool:
    if not math.isfinite(value):
        return allow_here
    if allow_here and value == 0.0:
        return True
    return abs(value) <= limit and value != 0.0


class MissionStore:
    """The mission on board.  ``replace`` is atomic: a rejected upload changes nothing."""

    def __init__(self) -> None:
        self.items: list[MissionItem] = []
        self.current = 0
        self.revision = 0  # incremented on every change (the executor restarts on it)

    def replace(self, items: Sequence[MissionItem]) -> tuple[int, int | None]:
        result, index = validate_items(items)
        if result == M.MAV_MISSION_ACCEPTED:
            self.items = [item for item in items]
            self.current = 0
            self.revision += 1
        return result, index

    def clear(self) -> None:
        self.items = []
        self.current = 0
        self.revision += 1

    def set_current(self, seq: int) -> bool:
        if not 0 <= seq < len(self.items):
            return False
        self.current = seq
        self.revision += 1
        return True
