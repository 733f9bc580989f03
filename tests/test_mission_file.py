"""Mission files: the shipped missions in both formats, the urban mission's geometry, round trips, error messages."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavwp  # noqa: E402

from xsf_sitl.wire.mission_file import (Mission, MissionFileError, MissionItem, home_item,  # noqa: E402
                                          load_mission, save_plan, save_waypoints)
from xsf_sitl.wire.geodesy import DEFAULT_HOME, Home, geodetic_to_ned  # noqa: E402
from xsf_sitl.wire.mavlink import mavlink  # noqa: E402

MISSIONS = Path(__file__).resolve().parents[1] / "missions"
NAMES = ("urban_square", "vertical_ascent", "hover")
NAV_WAYPOINT, NAV_LOITER_TIME, NAV_LAND, NAV_TAKEOFF, DO_CHANGE_SPEED = (
    mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_TIME, mavlink.MAV_CMD_NAV_LAND,
    mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_CMD_DO_CHANGE_SPEED)
CM = 0.01

HOME_LINE = "0\t1\t0\t16\t0\t0\t0\t0\t48.617222\t2.408611\t85\t1"
WAYPOINT_LINE = "{seq}\t0\t3\t16\t0\t0\t0\t0\t48.6173\t2.4087\t2.55\t1"


def _ned(item: MissionItem, home: Home = DEFAULT_HOME) -> np.ndarray:
    """North and east (m) of an item's latitude/longitude from the home point, on WGS-84."""
    return geodetic_to_ned(item.x, item.y, home.altitude_m, home)[:2]


@pytest.mark.parametrize("name", NAMES)
def test_shipped_missions_give_the_same_items_in_both_formats(name: str) -> None:
    waypoints = load_mission(MISSIONS / f"{name}.waypoints")
    plan = load_mission(MISSIONS / f"{name}.plan")
    assert waypoints.items == plan.items
    assert waypoints.home == plan.home == home_item(DEFAULT_HOME.latitude_deg, DEFAULT_HOME.longitude_deg,
                                                    DEFAULT_HOME.altitude_m)
    assert waypoints.items_for_upload() == plan.items_for_upload()
    items = waypoints.items
    assert items[0].command == NAV_TAKEOFF and items[-1].command == NAV_LAND
    assert np.allclose(_ned(items[0]), 0.0, atol=CM)  # taking off from home
    assert all(item.frame == mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT for item in items if item.command != DO_CHANGE_SPEED)
    assert all(item.autocontinue == 1 and item.current == 0 for item in items)


@pytest.mark.parametrize("name", NAMES)
def test_pymavlink_reads_the_waypoints_files_alike(name: str) -> None:
    """pymavlink's mavwp (the loader of MAVProxy's ``wp load``) sees the same items, the home line as item 0."""
    loader = mavwp.MAVWPLoader()
    loader.load(str(MISSIONS / f"{name}.waypoints"))
    mission = load_mission(MISSIONS / f"{name}.waypoints")
    for theirs, ours in zip(loader.wpoints, mission.items_for_upload(skip_home=False), strict=True):
        values = [theirs.param1, theirs.param2, theirs.param3, theirs.param4, theirs.x, theirs.y, theirs.z]
        assert (theirs.seq, theirs.frame, theirs.command, theirs.current, theirs.autocontinue) == (
            ours.seq, ours.frame, ours.command, ours.current, ours.autocontinue)
        assert MissionItem(ours.seq, ours.frame, ours.command, ours.current, ours.autocontinue, *values) == ours


def test_home_line_is_skipped_or_kept_for_upload() -> None:
    mission = load_mission(MISSIONS / "hover.waypoints")
    skipped = mission.items_for_upload(skip_home=True)
    kept = mission.items_for_upload(skip_home=False)
    assert [i.seq for i in skipped] == [0, 1, 2] and skipped[0].command == NAV_TAKEOFF
    assert [i.seq for i in kept] == [0, 1, 2, 3] and kept[0] == mission.home and kept[1].command == NAV_TAKEOFF


def test_vertical_ascent_and_hover() -> None:
    for name, altitude, hold in (("vertical_ascent", 5.0, 5.0), ("hover", 1.5, 3.0)):
        takeoff, loiter, land = load_mission(MISSIONS / f"{name}.plan").items
        assert takeoff.command == NAV_TAKEOFF and takeoff.z == altitude and math.isnan(takeoff.param4)
        assert loiter.command == NAV_LOITER_TIME and loiter.param1 == hold and loiter.z == altitude
        assert land.command == NAV_LAND and land.z == 0.0
        assert (loiter.x, loiter.y) == (land.x, land.y) == (takeoff.x, takeoff.y)  # straight up and down


def test_urban_square_geometry() -> None:
    """Take off to 2.55 m, 2 m/s, 10 m north, then four quarter turns each followed by an 8 m leg: a closed square."""
    items = load_mission(MISSIONS / "urban_square.waypoints").items
    takeoff, speed, *waypoints, land = items
    assert takeoff.command == NAV_TAKEOFF and takeoff.z == 2.55 and takeoff.param4 == 0.0
    assert speed.command == DO_CHANGE_SPEED and speed.frame == mavlink.MAV_FRAME_MISSION
    assert (speed.param1, speed.param2) == (1.0, 2.0)
    assert all(w.command == NAV_WAYPOINT and w.z == 2.55 for w in waypoints)
    assert land.command == NAV_LAND

    # Distinct points in order: an item at the same point as the previous one is a turn in place, the others fly
    # a straight leg.
    points = [_ned(takeoff)]
    turns: list[tuple[int, float]] = []  # (corner: index in points, yaw)
    moves: list[tuple[int, float]] = []  # (leg: index in legs, yaw)
    for w in waypoints:
        p = _ned(w)
        if np.linalg.norm(p - points[-1]) < CM:
            turns.append((len(points) - 1, w.param4))
        else:
            points.append(p)
            moves.append((len(points) - 2, w.param4))
    legs = np.diff(np.array(points), axis=0)
    lengths = np.linalg.norm(legs, axis=1)
    headings = np.degrees(np.arctan2(legs[:, 1], legs[:, 0])) % 360.0

    def off(yaw: float, heading: float) -> float:
        return abs((yaw - heading + 180.0) % 360.0 - 180.0)

    assert len(legs) == 5
    assert abs(legs[0][1]) < CM and abs(legs[0][0] - 10.0) < CM  # along x (north)
    square = legs[1:]
    assert np.all(np.abs(lengths[1:] - 8.0) < CM)
    assert np.linalg.norm(points[-1] - points[1]) < CM  # closed
    for a, b in zip(square, np.roll(square, -1, axis=0)):  # right angles: one leg's projection on the next
        assert abs(np.dot(a, b)) / np.linalg.norm(b) < CM
    # A quarter turn to the right at each corner before each leg of the square, to face that leg; every leg is
    # flown facing its direction.
    assert [corner for corner, _ in turns] == [1, 2, 3, 4]
    assert all(off(yaw, headings[corner]) < 0.1 for corner, yaw in turns)
    assert all(off(yaw, headings[leg]) < 0.1 for leg, yaw in moves)
    assert all(off(headings[k + 1] - headings[k], 90.0) < 0.1 for k in range(4))
    assert off(takeoff.param4, headings[0]) < 0.1
    assert np.linalg.norm(_ned(land) - points[-1]) < CM and land.z == 0.0


@pytest.mark.parametrize("name", NAMES)
def test_round_trips(name: str, tmp_path: Path) -> None:
    for source in (f"{name}.waypoints", f"{name}.plan"):
        mission = load_mission(MISSIONS / source)
        save_waypoints(mission, tmp_path / "m.waypoints")
        save_plan(mission, tmp_path / "m.plan")
        for copy in (tmp_path / "m.waypoints", tmp_path / "m.plan"):
            again = load_mission(copy)
            assert again.items == mission.items and again.home == mission.home


def test_shipped_files_are_what_the_writers_write(tmp_path: Path) -> None:
    for name in NAMES:
        mission = load_mission(MISSIONS / f"{name}.plan")
        save_waypoints(mission, tmp_path / "m.waypoints")
        save_plan(mission, tmp_path / "m.plan")
        assert (tmp_path / "m.waypoints").read_text() == (MISSIONS / f"{name}.waypoints").read_text()
        assert (tmp_path / "m.plan").read_text() == (MISSIONS / f"{name}.plan").read_text()


def test_round_trip_is_exact_for_awkward_numbers(tmp_path: Path) -> None:
    item = MissionItem(1, 3, 16, 0, 0, 1.0 / 3.0, -0.0, 1e-300, math.nan, 48.617222123456789, -2.5e-7, 1e6 + 0.1)
    other = MissionItem(2, 42, 31000, 0, 1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # unknown frame and command
    mission = Mission((item, other), home_item(-33.5, 151.25, math.nan), "memory")
    for path in (tmp_path / "a.waypoints", tmp_path / "a.plan"):
        (save_waypoints if path.suffix == ".waypoints" else save_plan)(mission, path)
        again = load_mission(path)
        assert again.items == mission.items and again.home == mission.home
    plan = json.loads((tmp_path / "a.plan").read_text())
    assert plan["mission"]["items"][0]["params"][3] is None  # NaN is null, as QGroundControl writes it
    assert plan["mission"]["plannedHomePosition"][2] is None


def test_content_decides_the_format(tmp_path: Path) -> None:
    path = tmp_path / "mission.txt"
    path.write_text((MISSIONS / "hover.plan").read_text())
    assert load_mission(path).items == load_mission(MISSIONS / "hover.waypoints").items


def _waypoints(*lines: str) -> str:
    return "\n".join(lines) + "\n"


WAYPOINT_ERRORS = [
    (_waypoints("QGC WPL 120", HOME_LINE), r"m\.waypoints:1: bad header: expected 'QGC WPL 110'.*'QGC WPL 120'"),
    ("", r"m\.waypoints:1: bad header: .*found an empty first line"),
    (_waypoints("QGC WPL 110", HOME_LINE, "1\t0\t3\t16\t0\t0\t0\t48.6\t2.4\t2.55\t1"),
     r"m\.waypoints:3: wrong column count: 11 fields, expected 12 \(seq current frame"),
    (_waypoints("QGC WPL 110", HOME_LINE, "1\t0\t3\t16\tabc\t0\t0\t0\t48.6\t2.4\t2.55\t1"),
     r"m\.waypoints:3: field param1 is not a number: 'abc'"),
    (_waypoints("QGC WPL 110", HOME_LINE, "1\t0\t3.5\t16\t0\t0\t0\t0\t48.6\t2.4\t2.55\t1"),
     r"m\.waypoints:3: field frame is not an integer: '3.5'"),
    (_waypoints("QGC WPL 110", HOME_LINE, "1\t0\t3\t16\t0\t0\t0\t0\t48.6\t2.4\t2.55\t2"),
     r"m\.waypoints:3: field autocontinue = 2 is out of range 0..1"),
    (_waypoints("QGC WPL 110", HOME_LINE, "", WAYPOINT_LINE.format(seq=1), "2\t0\t3\t21\t0\t0\t0\t0\tnan\t2.4\t0\t1"),
     r"m\.waypoints:5: NaN latitude/longitude \(x/y\) on NAV command 21 \(MAV_CMD_NAV_LAND\)"),
    (_waypoints("QGC WPL 110", HOME_LINE, WAYPOINT_LINE.format(seq=1), WAYPOINT_LINE.format(seq=5)),
     r"m\.waypoints:4: seq out of order: 5, expected 2"),
    (_waypoints("QGC WPL 110", WAYPOINT_LINE.format(seq=1)), r"m\.waypoints:2: seq out of order: 1, expected 0"),
    (_waypoints("QGC WPL 110"), r"m\.waypoints: empty mission: no items after the header"),
    (_waypoints("QGC WPL 110", HOME_LINE), r"m\.waypoints: empty mission: only the home line \(item 0\)"),
]


@pytest.mark.parametrize("text, message", WAYPOINT_ERRORS, ids=range(len(WAYPOINT_ERRORS)))
def test_waypoints_errors(text: str, message: str, tmp_path: Path) -> None:
    path = tmp_path / "m.waypoints"
    path.write_text(text)
    with pytest.raises(MissionFileError, match=message):
        load_mission(path)


def test_unknown_frames_and_commands_are_left_to_the_vehicle(tmp_path: Path) -> None:
    path = tmp_path / "m.waypoints"
    path.write_text(_waypoints("QGC WPL 100", HOME_LINE, "1\t0\t42\t31000\t0\t0\t0\t0\tnan\tnan\t0\t1"))
    (item,) = load_mission(path).items
    assert (item.frame, item.command) == (42, 31000) and math.isnan(item.x)  # NaN only matters on NAV commands


def _plan(**changes: object) -> dict:
    plan = json.loads((MISSIONS / "hover.plan").read_text())
    for dotted, value in changes.items():
        *parents, key = dotted.split("__")
        node = plan
        for parent in parents:
            node = node[int(parent)] if parent.isdigit() else node[parent]
        if value is KeyError:
            del node[int(key) if key.isdigit() else key]
        else:
            node[int(key) if key.isdigit() else key] = value
    return plan


PLAN_ERRORS = [
    (_plan(fileType="Fence"), r"m\.plan: not a QGroundControl plan: fileType is 'Fence'"),
    (_plan(fileType=KeyError), r"m\.plan: missing key 'fileType'"),
    (_plan(mission=KeyError), r"m\.plan: missing key 'mission'"),
    (_plan(mission__plannedHomePosition=KeyError), r"m\.plan: mission: missing key 'plannedHomePosition'"),
    (_plan(mission__plannedHomePosition=[1, 2]), r"m\.plan: mission\.plannedHomePosition: expected a list of 3"),
    (_plan(mission__items=KeyError), r"m\.plan: mission: missing key 'items'"),
    (_plan(mission__items=[]), r"m\.plan: empty mission: mission\.items is empty"),
    (_plan(mission__items__1__params=KeyError), r"m\.plan: mission\.items\[1\]: missing key 'params'"),
    (_plan(mission__items__2__command=KeyError), r"m\.plan: mission\.items\[2\]: missing key 'command'"),
    (_plan(mission__items__1__params=[0, 0, 0]), r"m\.plan: mission\.items\[1\]: params: expected a list of 7"),
    (_plan(mission__items__0__params__4=None),
     r"m\.plan: mission\.items\[0\]: NaN latitude/longitude \(x/y\) on NAV command 22 \(MAV_CMD_NAV_TAKEOFF\)"),
    (_plan(mission__items__0__type="ComplexItem"),
     r"m\.plan: mission\.items\[0\]: unsupported item type 'ComplexItem' \(only 'SimpleItem'\)"),
    (_plan(mission__items__2__frame="3"), r"m\.plan: mission\.items\[2\]: frame: expected an integer 0\.\.255"),
    (_plan(mission__items__1__autoContinue=1), r"m\.plan: mission\.items\[1\]: autoContinue is not true/false"),
]


@pytest.mark.parametrize("plan, message", PLAN_ERRORS, ids=range(len(PLAN_ERRORS)))
def test_plan_errors(plan: dict, message: str, tmp_path: Path) -> None:
    path = tmp_path / "m.plan"
    path.write_text(json.dumps(plan, indent=4))
    with pytest.raises(MissionFileError, match=message):
        load_mission(path)


def test_plan_json_syntax_error_names_the_line(tmp_path: Path) -> None:
    path = tmp_path / "m.plan"
    lines = (MISSIONS / "hover.plan").read_text().splitlines()
    line = next(i for i, text in enumerate(lines) if '"circles"' in text)
    lines[line] = lines[line].rstrip(",")  # '"circles": []' without its comma: the parser stops on the next line
    path.write_text("\n".join(lines))
    with pytest.raises(MissionFileError, match=rf"m\.plan:{line + 2}: JSON syntax error: Expecting ',' delimiter"):
        load_mission(path)


def test_unreadable_file(tmp_path: Path) -> None:
    with pytest.raises(MissionFileError, match=r"missing\.waypoints: cannot read: No such file"):
        load_mission(tmp_path / "missing.waypoints")
    (tmp_path / "bin.plan").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(MissionFileError, match=r"bin\.plan: not a text file"):
        load_mission(tmp_path / "bin.plan")


def test_writers_need_a_home(tmp_path: Path) -> None:
    mission = Mission(load_mission(MISSIONS / "hover.plan").items, None, "memory")
    for writer in (save_waypoints, save_plan):
        with pytest.raises(MissionFileError, match="needs a home position"):
            writer(mission, tmp_path / "x")
