"""The firmware's ground-station endpoint against real pymavlink clients over loopback UDP.

No simulator: a background thread polls the link every 10 ms with the elapsed wall time and feeds the commander
an estimate at home on the ground.  The ground station listens (``udpin:``) on an ephemeral port given to the
link as its output; tests that need it also write to the link's own port (``udpout:``).
"""

from __future__ import annotations

import dataclasses
import importlib.util
import os
import random
import struct
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

os.environ["MAVLINK20"] = "1"
import pytest  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from firmware_bridge.params import INTEGER, SPECS  # noqa: E402
from xsf_sitl.wire.geodesy import DEFAULT_HOME  # noqa: E402
from xsf_sitl.wire.ground_station import FlightWatch, GroundStation, WatchEnd  # noqa: E402
from xsf_sitl.wire.mavlink import (PX4_CUSTOM_MAIN_MODE_AUTO, PX4_CUSTOM_SUB_MODE_AUTO_LAND,  # noqa: E402
                                   PX4_CUSTOM_SUB_MODE_AUTO_LOITER, PX4_CUSTOM_SUB_MODE_AUTO_MISSION,
                                   PX4_CUSTOM_SUB_MODE_AUTO_TAKEOFF, mode_flags, px4_custom_mode)
from xsf_sitl.wire.mission_file import GLOBAL_FRAMES, MissionItem  # noqa: E402

from .helpers import Vehicle, collect, command, listener, next_of, port_of, same_item, until, wait  # noqa: E402

if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":  # mavutil was imported before MAVLINK20 was set
    mavutil.set_dialect(mavutil.current_dialect)
mavlink = mavutil.mavlink

LAT, LON, HOME_ALT = DEFAULT_HOME.latitude_deg, DEFAULT_HOME.longitude_deg, DEFAULT_HOME.altitude_m
AUTO_LOITER, AUTO_TAKEOFF, AUTO_MISSION, AUTO_LAND = (
    px4_custom_mode(PX4_CUSTOM_MAIN_MODE_AUTO, sub) for sub in (PX4_CUSTOM_SUB_MODE_AUTO_LOITER,
                                                                PX4_CUSTOM_SUB_MODE_AUTO_TAKEOFF,
                                                                PX4_CUSTOM_SUB_MODE_AUTO_MISSION,
                                                                PX4_CUSTOM_SUB_MODE_AUTO_LAND))
AUTO, MISSION_MODE = PX4_CUSTOM_MAIN_MODE_AUTO, PX4_CUSTOM_SUB_MODE_AUTO_MISSION
LOITER = PX4_CUSTOM_SUB_MODE_AUTO_LOITER
M = mavlink
RELATIVE, RELATIVE_INT = M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
NAN = float("nan")
KEY = bytes(range(32))
ANSWER_S = 3.0  # how long an answer that must come may take on a loaded machine (returns when it comes)

MISSION = [
    MissionItem(0, RELATIVE, M.MAV_CMD_NAV_TAKEOFF, 0, 1, 0.0, 0.0, 0.0, NAN, LAT, LON, 2.5),
    MissionItem(1, RELATIVE_INT, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, NAN, LAT + 1e-4, LON, 2.5),  # _INT twin
    MissionItem(2, M.MAV_FRAME_MISSION, M.MAV_CMD_DO_CHANGE_SPEED, 0, 1, 1.0, 1.5, -1.0, 0.0, 0.0, 0.0, 0.0),
    MissionItem(3, RELATIVE, M.MAV_CMD_NAV_LOITER_TIME, 0, 1, 2.0, 0.0, 0.0, 0.0, LAT + 1e-4, LON + 1e-4, 3.0),  # 2 s
    MissionItem(4, RELATIVE, M.MAV_CMD_NAV_LAND, 0, 1, 0.0, 0.0, 0.0, NAN, LAT, LON, 0.0),
]


@pytest.fixture
def station() -> Iterator[tuple[mavutil.mavfile, Vehicle]]:
    """(ground station, vehicle), the station having heard the vehicle's first heartbeat."""
    conn = listener()
    vehicle = Vehicle([("127.0.0.1", port_of(conn))])
    assert wait(conn, "HEARTBEAT") is not None
    yield conn, vehicle
    vehicle.close()
    conn.close()


def send_item(conn: mavutil.mavfile, item: MissionItem, legacy: bool = False) -> None:
    head = (1, 1, item.seq, item.frame, item.command, item.current, item.autocontinue,
            item.param1, item.param2, item.param3, item.param4)
    if legacy:
        conn.mav.mission_item_send(*head, item.x, item.y, item.z, 0)
    else:
        scale = 1e7 if item.frame in GLOBAL_FRAMES else 1.0
        conn.mav.mission_item_int_send(*head, round(item.x * scale), round(item.y * scale), item.z, 0)


def upload(conn: mavutil.mavfile, items: Sequence[MissionItem], legacy: bool = False,
           answer: Callable[[int, int], bool] = lambda seq, times: True, timeout: float = 3.0) -> tuple[int, list[int]]:
    """Upload as MAVSDK does; ``answer(seq, times asked)`` False leaves a request unanswered.

    Returns the MISSION_ACK result and the sequence numbers requested, in order."""
    conn.mav.mission_count_send(1, 1, len(items), 0)
    requested: list[int] = []
    while True:
        msg = wait(conn, ["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], timeout)
        assert msg is not None, f"upload stalled after requests {requested}"
        if msg.get_type() == "MISSION_ACK":
            return msg.type, requested
        assert msg.get_type() == "MISSION_REQUEST_INT"
        assert (msg.target_system, msg.target_component) == (255, 190)
        requested.append(msg.seq)
        if answer(msg.seq, requested.count(msg.seq)):
            send_item(conn, items[msg.seq], legacy)


def item_from_wire(msg: Any) -> MissionItem:
    scale = 1e7 if msg.get_type() == "MISSION_ITEM_INT" and msg.frame in GLOBAL_FRAMES else 1.0
    return MissionItem(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue, msg.param1, msg.param2,
                       msg.param3, msg.param4, msg.x / scale, msg.y / scale, msg.z)


def download(conn: mavutil.mavfile, legacy: bool = False) -> list[MissionItem]:
    conn.mav.mission_request_list_send(1, 1, 0)
    count = wait(conn, "MISSION_COUNT")
    assert count is not None
    items = []
    for seq in range(count.count):
        if legacy:
            conn.mav.mission_request_send(1, 1, seq, 0)
        else:
            conn.mav.mission_request_int_send(1, 1, seq, 0)
        msg = wait(conn, "MISSION_ITEM" if legacy else "MISSION_ITEM_INT", where=lambda m: m.seq == seq)
        assert msg is not None, f"no item {seq}"
        items.append(item_from_wire(msg))
    conn.mav.mission_ack_send(1, 1, mavlink.MAV_MISSION_ACCEPTED, 0)
    return items


def through_marker(conn: mavutil.mavfile, timeout: float = 3.0) -> list[Any]:
    """Every message up to the answer to a marker request sent now (REQUEST_MESSAGE AUTOPILOT_VERSION): the link
    handles datagrams in order and answers each at once, so all it sent for the requests before is in the list."""
    conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                               0, 0, 0, 0, 0, 0)
    marker, before = next_of(conn, "AUTOPILOT_VERSION", timeout)
    assert marker is not None, f"no answer to the marker request within {timeout} s"
    return before


def param_value(conn: mavutil.mavfile, name: str, timeout: float = 1.0) -> Any:
    return wait(conn, "PARAM_VALUE", timeout, lambda m: m.param_id == name)


# ------------------------------------------------------------------------------------------------- telemetry
def test_streams_rates_and_heartbeat_content(station) -> None:
    conn, _ = station
    messages = collect(conn, 2.05)
    counts: dict[str, int] = {}
    for _, msg in messages:
        counts[msg.get_type()] = counts.get(msg.get_type(), 0) + 1
    # sent at t = 0 (but the heartbeat, already read), then every interval up to t = 2
    expected = {"HEARTBEAT": 2, "SYS_STATUS": 3, "EXTENDED_SYS_STATE": 11, "ATTITUDE": 41, "ATTITUDE_QUATERNION": 41,
                "GLOBAL_POSITION_INT": 21, "LOCAL_POSITION_NED": 21, "GPS_RAW_INT": 11, "MISSION_CURRENT": 3,
                "HOME_POSITION": 2}
    for kind, n in expected.items():
        assert 0.85 * n - 1 <= counts.get(kind, 0) <= n + 1, (kind, counts.get(kind, 0), n)
    last = {msg.get_type(): msg for _, msg in messages}
    hb = last["HEARTBEAT"]
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
    assert (hb.type, hb.autopilot, hb.custom_mode) == (M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, AUTO_LOITER)
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == mavlink.MAV_STATE_STANDBY
    sensors = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
               | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
               | mavlink.MAV_SYS_STATUS_SENSOR_GPS)
    sys_status = last["SYS_STATUS"]
    for bits in (sys_status.onboard_control_sensors_present, sys_status.onboard_control_sensors_enabled,
                 sys_status.onboard_control_sensors_health):
        assert bits & sensors == sensors
    assert sys_status.battery_remaining == -1
    assert last["EXTENDED_SYS_STATE"].landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
    position = last["GLOBAL_POSITION_INT"]
    assert (position.lat, position.lon) == (round(LAT * 1e7), round(LON * 1e7))
    assert (position.alt, position.relative_alt) == (round(HOME_ALT * 1000), 0)
    assert last["GPS_RAW_INT"].fix_type == mavlink.GPS_FIX_TYPE_3D_FIX
    assert last["ATTITUDE_QUATERNION"].q1 == 1.0
    assert last["MISSION_CURRENT"].total == 0


def test_home_position_and_autopilot_version_on_request(station) -> None:
    conn, _ = station
    assert command(conn, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION) == 0
    home = wait(conn, "HOME_POSITION", 0.3)
    assert home is not None
    assert (home.latitude, home.longitude, home.altitude) == (round(LAT * 1e7), round(LON * 1e7), round(HOME_ALT * 1e3))
    assert command(conn, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0
    version = wait(conn, "AUTOPILOT_VERSION", 0.3)
    assert version is not None
    for capability in (mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT, mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
                       mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2, mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT):
        assert version.capabilities & capability
    assert command(conn, mavlink.MAV_CMD_REQUEST_MESSAGE, 9999) == mavlink.MAV_RESULT_UNSUPPORTED


def test_set_message_interval(station) -> None:
    conn, _ = station
    assert command(conn, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, -1) == 0
    assert command(conn, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 50_000) == 0
    kinds = [msg.get_type() for t, msg in collect(conn, 1.0) if t > 0.05]
    assert "ATTITUDE" not in kinds
    assert 14 <= kinds.count("GLOBAL_POSITION_INT") <= 21
    assert command(conn, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, 0) == 0
    assert wait(conn, "ATTITUDE", 0.3) is not None
    assert command(conn, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1000) == mavlink.MAV_RESULT_UNSUPPORTED
    assert command(conn, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 30, -5) == mavlink.MAV_RESULT_DENIED


# ------------------------------------------------------------------------------------------------- commands
def test_arm_and_disarm_are_acked_and_echoed(station) -> None:
    conn, vehicle = station
    assert command(conn, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
    # echoed at once: the HEARTBEAT goes out in the poll that acked the command, before that poll's streams
    # (ATTITUDE is due every fifth poll), not with the 1 Hz stream
    heartbeat, before = next_of(conn, "HEARTBEAT")
    assert heartbeat is not None and heartbeat.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert "ATTITUDE" not in [m.get_type() for m in before], before
    assert heartbeat.system_status == mavlink.MAV_STATE_ACTIVE
    assert any(m.get_type() == "STATUSTEXT" and m.text == "armed" for m in before), before
    assert vehicle.commander.armed
    assert command(conn, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0) == mavlink.MAV_RESULT_ACCEPTED
    heartbeat = wait(conn, "HEARTBEAT", 0.1)
    assert heartbeat is not None and not heartbeat.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert command(conn, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, NAN) == mavlink.MAV_RESULT_DENIED
    assert command(conn, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 2) == mavlink.MAV_RESULT_DENIED
    assert not vehicle.commander.armed


def test_takeoff_altitudes(station) -> None:
    conn, vehicle = station

    def targets(altitude: float) -> bool:
        """The commander's position setpoint heads ``altitude`` above home (to float32 round-off)."""
        def now() -> bool:
            with vehicle.lock:
                return (vehicle.setpoint.kind == "position"
                        and -float(vehicle.setpoint.target_ned[2]) == pytest.approx(altitude))
        return until(now, 2.0)

    assert command(conn, mavlink.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7) == mavlink.MAV_RESULT_DENIED  # disarmed
    conn.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 4.0, mavlink.MAV_PARAM_TYPE_REAL32)
    assert param_value(conn, "MIS_TAKEOFF_ALT").param_value == 4.0
    assert command(conn, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    assert command(conn, mavlink.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7) == 0  # as MAVSDK: NaN everywhere
    heartbeat = wait(conn, "HEARTBEAT", 0.1, lambda m: m.custom_mode == AUTO_TAKEOFF)
    assert heartbeat is not None
    assert targets(4.0)
    # COMMAND_LONG: altitude AMSL, as PX4 (QGroundControl sends home altitude + take-off height)
    assert command(conn, mavlink.MAV_CMD_NAV_TAKEOFF, NAN, 0, 0, NAN, NAN, NAN, HOME_ALT + 3.0) == 0
    assert targets(3.0)
    # COMMAND_INT in GLOBAL_RELATIVE_ALT: above home
    conn.mav.command_int_send(1, 1, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0,
                              NAN, 0, 0, NAN, 0, 0, 5.0)
    ack = wait(conn, "COMMAND_ACK", 0.5, lambda m: m.command == mavlink.MAV_CMD_NAV_TAKEOFF)
    assert ack is not None and ack.result == 0
    assert targets(5.0)
    assert command(conn, mavlink.MAV_CMD_NAV_LAND) == 0
    assert wait(conn, "HEARTBEAT", 0.1, lambda m: m.custom_mode == AUTO_LAND) is not None


def test_unsupported_denied_and_foreign_commands(station) -> None:
    conn, vehicle = station
    assert command(conn, 31000) == mavlink.MAV_RESULT_UNSUPPORTED
    assert command(conn, mavlink.MAV_CMD_DO_SET_MODE, mode_flags(False), 99, 0) == mavlink.MAV_RESULT_UNSUPPORTED
    assert command(conn, M.MAV_CMD_DO_SET_MODE, 0, AUTO, LOITER) == M.MAV_RESULT_UNSUPPORTED  # no custom bit
    assert command(conn, mavlink.MAV_CMD_DO_SET_MODE, mode_flags(False), NAN, 0) == mavlink.MAV_RESULT_DENIED
    # no mission yet:
    assert command(conn, M.MAV_CMD_DO_SET_MODE, mode_flags(True), AUTO, MISSION_MODE) == M.MAV_RESULT_DENIED
    assert command(conn, mavlink.MAV_CMD_DO_CHANGE_SPEED, 1, NAN) == mavlink.MAV_RESULT_DENIED
    assert command(conn, mavlink.MAV_CMD_DO_CHANGE_SPEED, 1, 3.0) == mavlink.MAV_RESULT_ACCEPTED
    assert command(conn, mavlink.MAV_CMD_NAV_LAND) == mavlink.MAV_RESULT_DENIED  # disarmed
    assert command(conn, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH) == mavlink.MAV_RESULT_DENIED
    assert command(conn, mavlink.MAV_CMD_REQUEST_MESSAGE, NAN) == mavlink.MAV_RESULT_DENIED
    conn.mav.command_int_send(1, 1, 0, 31001, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    ack = wait(conn, "COMMAND_ACK", 0.5, lambda m: m.command == 31001)
    assert ack is not None and ack.result == mavlink.MAV_RESULT_UNSUPPORTED
    assert ack.target_system == 255 and ack.target_component == 190
    assert command(conn, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=(7, 1)) is None  # another vehicle's
    assert command(conn, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=(1, 42)) is None  # another component's
    assert command(conn, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=(1, 0)) == mavlink.MAV_RESULT_ACCEPTED
    assert vehicle.link.stats["other_target"] == 2


def denied_with(conn: mavutil.mavfile, cmd: int, *params: float, timeout: float = 1.0) -> tuple[int | None, str]:
    """COMMAND_LONG -> (its COMMAND_ACK's result, the text of the first STATUSTEXT with "denied" around it)."""
    conn.mav.command_long_send(1, 1, cmd, 0, *params, *[0.0] * (7 - len(params)))
    result, text = None, ""
    deadline = time.monotonic() + timeout
    while (remaining := deadline - time.monotonic()) > 0 and (result is None or not text):
        msg = conn.recv_match(type=["COMMAND_ACK", "STATUSTEXT"], blocking=True, timeout=remaining)
        if msg is not None and msg.get_type() == "COMMAND_ACK" and msg.command == cmd:
            result = msg.result
        elif msg is not None and msg.get_type() == "STATUSTEXT" and "denied" in msg.text and not text:
            text = msg.text
    return result, text


def test_a_denied_command_says_why(station) -> None:
    # PX4 answers a refused command with a STATUSTEXT that says why; so does the firmware, every DENIED.
    conn, vehicle = station
    takeoff, arm = mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_CMD_COMPONENT_ARM_DISARM
    cases = [  # (command and params, fragments of the reason), in this order (arming in the middle)
        ((takeoff, *[NAN] * 7), ("takeoff denied", "not armed")),
        ((mavlink.MAV_CMD_NAV_LAND,), ("land denied", "not armed")),
        ((mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH,), ("return denied", "not armed")),
        ((mavlink.MAV_CMD_DO_SET_MODE, mode_flags(True), AUTO, MISSION_MODE), ("mission denied", "no mission")),
        ((mavlink.MAV_CMD_DO_CHANGE_SPEED, 1, NAN), ("speed change denied", "nan")),
        ((mavlink.MAV_CMD_REQUEST_MESSAGE, NAN), ("request message denied",)),
        ((mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 30, -5), ("message interval denied", "-5")),
        ((mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, 3), ("mission current denied", "3")),
        ((arm, 2), ("arm denied", "2")),
        ((arm, 1), ()),  # accepted
        # MAVProxy's ``takeoff 2``: COMMAND_LONG, params 1-6 zero, param 7 the altitude as typed, which is AMSL
        ((takeoff, 0, 0, 0, 0, 0, 0, 2.0), ("takeoff denied", "2.0 m AMSL", f"home is {HOME_ALT:.1f} m AMSL")),
    ]
    for (cmd, *params), fragments in cases:
        result, text = denied_with(conn, cmd, *params)
        if not fragments:
            assert result == mavlink.MAV_RESULT_ACCEPTED and not text, (cmd, result, text)
            continue
        assert result == mavlink.MAV_RESULT_DENIED, (cmd, result)
        assert all(f in text for f in fragments), (cmd, text)
        assert len(text) < 50, text  # one STATUSTEXT, not chunks a ground station may show apart
    assert vehicle.commander.armed and vehicle.commander.mode.name == "HOLD"  # nothing of the denied happened


def test_mode_change_is_echoed_at_once(station) -> None:
    conn, vehicle = station
    assert upload(conn, MISSION)[0] == mavlink.MAV_MISSION_ACCEPTED
    assert command(conn, M.MAV_CMD_DO_SET_MODE, mode_flags(True), AUTO, MISSION_MODE) == M.MAV_RESULT_ACCEPTED
    # echoed at once: the HEARTBEAT goes out in the poll that acked the command, before that poll's streams
    heartbeat, before = next_of(conn, "HEARTBEAT")
    assert heartbeat is not None and heartbeat.custom_mode == AUTO_MISSION
    assert "ATTITUDE" not in [m.get_type() for m in before], before
    current = wait(conn, "MISSION_CURRENT", 1.5)
    assert current is not None and current.mission_state == mavlink.MISSION_STATE_ACTIVE
    assert current.total == len(MISSION)
    assert command(conn, M.MAV_CMD_DO_SET_MODE, mode_flags(False), AUTO, LOITER) == M.MAV_RESULT_ACCEPTED
    assert wait(conn, "HEARTBEAT", 0.1, lambda m: m.custom_mode == AUTO_LOITER) is not None
    assert command(conn, mavlink.MAV_CMD_MISSION_START, 2, 4) == mavlink.MAV_RESULT_ACCEPTED
    heartbeat = wait(conn, "HEARTBEAT", 0.1)
    assert heartbeat is not None and heartbeat.custom_mode == AUTO_MISSION
    assert vehicle.commander.mission.current == 2


# ------------------------------------------------------------------------------------------------- mission
def test_mission_round_trip(station) -> None:
    conn, vehicle = station
    result, requested = upload(conn, MISSION)
    assert result == mavlink.MAV_MISSION_ACCEPTED
    assert requested == list(range(len(MISSION)))
    stored = vehicle.commander.mission.items
    assert len(stored) == len(MISSION)
    assert all(same_item(s, m, 1e-7) for s, m in zip(stored, MISSION))
    assert {item.frame for item in stored} == {M.MAV_FRAME_MISSION, RELATIVE, RELATIVE_INT}
    back = download(conn)
    assert all(same_item(b, s) for b, s in zip(back, stored)) and len(back) == len(stored)
    assert [item.current for item in back] == [1, 0, 0, 0, 0]
    legacy = download(conn, legacy=True)  # MISSION_REQUEST is answered with MISSION_ITEM (floats)
    assert all(same_item(b, s, 1e-5) for b, s in zip(legacy, stored)) and len(legacy) == len(stored)
    current = wait(conn, "MISSION_CURRENT", 1.5)
    assert (current.total, current.mission_state) == (len(MISSION), mavlink.MISSION_STATE_NOT_STARTED)


def test_legacy_mission_item_upload_and_home_line(station) -> None:
    conn, vehicle = station
    assert upload(conn, MISSION, legacy=True)[0] == mavlink.MAV_MISSION_ACCEPTED
    assert all(same_item(s, m, 1e-5) for s, m in zip(vehicle.commander.mission.items, MISSION))
    # MAVProxy's wp load sends a .waypoints file's home line (frame GLOBAL, NAV_WAYPOINT) as item 0: dropped
    home = MissionItem(0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, 1, 1, 0.0, 0.0, 0.0, 0.0, LAT, LON, HOME_ALT)
    with_home = [home] + [dataclasses.replace(m, seq=m.seq + 1) for m in MISSION[:2]]
    assert upload(conn, with_home)[0] == mavlink.MAV_MISSION_ACCEPTED
    stored = vehicle.commander.mission.items
    assert [(item.seq, item.command) for item in stored] == [(0, M.MAV_CMD_NAV_TAKEOFF), (1, M.MAV_CMD_NAV_WAYPOINT)]
    assert vehicle.link.stats["home_line_dropped"] == 1


# the link forwards the store's verdict (a MAV_MISSION_RESULT)
@pytest.mark.parametrize(("bad", "legacy", "result"), [
    (dataclasses.replace(MISSION[1], command=M.MAV_CMD_DO_SET_SERVO), False, mavlink.MAV_MISSION_UNSUPPORTED),
    (dataclasses.replace(MISSION[1], frame=mavlink.MAV_FRAME_LOCAL_NED), False, mavlink.MAV_MISSION_UNSUPPORTED_FRAME),
    (dataclasses.replace(MISSION[1], x=NAN), True, mavlink.MAV_MISSION_INVALID_PARAM5_X),  # NaN latitude: legacy floats
    (dataclasses.replace(MISSION[1], x=214.7), False, mavlink.MAV_MISSION_INVALID_PARAM5_X),  # beyond 90 deg as degE7
    (dataclasses.replace(MISSION[1], z=NAN), False, mavlink.MAV_MISSION_INVALID_PARAM7),
], ids=["unsupported-command", "unsupported-frame", "nan-latitude", "latitude-out-of-range", "nan-altitude"])
def test_rejected_mission_leaves_the_old_one(station, bad: MissionItem, legacy: bool, result: int) -> None:
    conn, vehicle = station
    assert upload(conn, MISSION)[0] == mavlink.MAV_MISSION_ACCEPTED
    old = list(vehicle.commander.mission.items)
    mission = [MISSION[0], bad, MISSION[2]]
    assert upload(conn, mission, legacy=legacy)[0] == result
    assert vehicle.commander.mission.items == old
    assert wait(conn, "STATUSTEXT", 0.5, lambda m: m.text.startswith("mission rejected")) is not None


def test_mission_count_over_the_limit_is_no_space(station) -> None:
    conn, _ = station
    conn.mav.mission_count_send(1, 1, 600, 0)
    ack = wait(conn, ["MISSION_ACK", "MISSION_REQUEST_INT"], 0.5)
    assert ack is not None and ack.get_type() == "MISSION_ACK" and ack.type == mavlink.MAV_MISSION_NO_SPACE
    assert wait(conn, "MISSION_REQUEST_INT", 0.3) is None


def test_lost_and_out_of_sequence_items_are_rerequested(station) -> None:
    conn, vehicle = station
    result, requested = upload(conn, MISSION, answer=lambda seq, times: not (seq == 2 and times == 1))
    assert result == mavlink.MAV_MISSION_ACCEPTED
    assert requested == [0, 1, 2, 2, 3, 4]
    assert vehicle.link.stats["mission_item_rerequested"] == 1
    # an item out of sequence is ignored and the wanted one asked for again at once
    conn.mav.mission_count_send(1, 1, 3, 0)
    assert wait(conn, "MISSION_REQUEST_INT", 0.5).seq == 0
    send_item(conn, MISSION[0])
    assert wait(conn, "MISSION_REQUEST_INT", 0.5).seq == 1
    send_item(conn, MISSION[2])
    start = time.monotonic()
    request = wait(conn, "MISSION_REQUEST_INT", 0.5)
    assert request.seq == 1 and time.monotonic() - start < 0.2
    send_item(conn, MISSION[1])
    assert wait(conn, "MISSION_REQUEST_INT", 0.5).seq == 2
    send_item(conn, MISSION[2])
    assert wait(conn, "MISSION_ACK", 0.5).type == mavlink.MAV_MISSION_ACCEPTED
    assert len(vehicle.commander.mission.items) == 3


def test_abandoned_upload_is_cancelled_and_the_old_mission_kept(station) -> None:
    conn, vehicle = station
    assert upload(conn, MISSION)[0] == mavlink.MAV_MISSION_ACCEPTED
    old = list(vehicle.commander.mission.items)
    start = time.monotonic()
    result, requested = upload(conn, MISSION[:3], answer=lambda seq, times: seq == 0)
    elapsed = time.monotonic() - start
    assert result == mavlink.MAV_MISSION_OPERATION_CANCELLED
    assert requested == [0] + [1] * 6  # the request and five re-requests, 0.25 s apart
    assert 1.2 < elapsed < 2.5
    assert vehicle.commander.mission.items == old


def test_clear_set_current_and_other_mission_types(station) -> None:
    conn, vehicle = station
    assert upload(conn, MISSION)[0] == mavlink.MAV_MISSION_ACCEPTED
    conn.mav.mission_set_current_send(1, 1, 3)
    assert wait(conn, "MISSION_CURRENT", 0.3, lambda m: m.seq == 3) is not None
    assert vehicle.commander.mission.current == 3
    conn.mav.mission_request_list_send(1, 1, mavlink.MAV_MISSION_TYPE_FENCE)
    ack = wait(conn, "MISSION_ACK", 0.5)
    assert (ack.type, ack.mission_type) == (mavlink.MAV_MISSION_UNSUPPORTED, mavlink.MAV_MISSION_TYPE_FENCE)
    conn.mav.mission_clear_all_send(1, 1, 0)
    assert wait(conn, "MISSION_ACK", 0.5).type == mavlink.MAV_MISSION_ACCEPTED
    assert vehicle.commander.mission.items == []
    assert download(conn) == []
    assert upload(conn, MISSION[:2])[0] == mavlink.MAV_MISSION_ACCEPTED
    assert upload(conn, [])[0] == mavlink.MAV_MISSION_ACCEPTED  # count 0 clears too
    assert vehicle.commander.mission.items == []


def test_commander_events_are_sent(station) -> None:
    conn, vehicle = station
    long_text = "".join(f"{i:02d}" for i in range(60))  # 120 characters: three chunks
    with vehicle.lock:
        vehicle.commander.events.append(("item_reached", 3))
        vehicle.commander.events.append(("statustext", (4, long_text)))
    reached, _ = next_of(conn, "MISSION_ITEM_REACHED")
    assert reached is not None and reached.seq == 3
    # the events go out in one poll, in order: the three chunks follow at once (no other STATUSTEXT is due)
    chunks = [m for m in through_marker(conn) if m.get_type() == "STATUSTEXT"]
    assert len({m.id for m in chunks}) == 1 and chunks[0].id != 0 and chunks[0].severity == 4
    assert "".join(m.text for m in sorted(chunks, key=lambda m: m.chunk_seq)) == long_text


# ------------------------------------------------------------------------------------------------- parameters
def test_parameter_protocol(station) -> None:
    conn, vehicle = station
    conn.mav.param_request_list_send(1, 1)
    values = {}
    while (msg := wait(conn, "PARAM_VALUE", 0.5)) is not None:
        values[msg.param_id] = msg
    assert set(values) == set(SPECS)
    assert {m.param_count for m in values.values()} == {len(SPECS)}
    assert sorted(m.param_index for m in values.values()) == list(range(len(SPECS)))
    # floats REAL32; the integers INT32 with PX4's byte-wise encoding (the int32's bytes in the float field)
    assert {n for n, m in values.items() if m.param_type == mavlink.MAV_PARAM_TYPE_INT32} == INTEGER
    assert {m.param_type for n, m in values.items() if n not in INTEGER} == {mavlink.MAV_PARAM_TYPE_REAL32}
    assert int32_of(values["NAV_DLL_ACT"].param_value) == 2
    assert values["MIS_TAKEOFF_ALT"].param_value == 2.5
    conn.mav.param_request_read_send(1, 1, b"MIS_TAKEOFF_ALT", -1)
    assert param_value(conn, "MIS_TAKEOFF_ALT").param_value == 2.5
    index = values["NAV_ACC_RAD"].param_index
    conn.mav.param_request_read_send(1, 1, b"", index)
    assert wait(conn, "PARAM_VALUE", 0.5).param_id == "NAV_ACC_RAD"
    conn.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 5.0, mavlink.MAV_PARAM_TYPE_REAL32)
    assert param_value(conn, "MIS_TAKEOFF_ALT").param_value == 5.0
    conn.mav.param_request_read_send(1, 1, b"MIS_TAKEOFF_ALT", -1)
    assert param_value(conn, "MIS_TAKEOFF_ALT").param_value == 5.0
    assert vehicle.params["MIS_TAKEOFF_ALT"] == 5.0
    # out of range: the unchanged value comes back, with a STATUSTEXT
    conn.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 1000.0, mavlink.MAV_PARAM_TYPE_REAL32)
    after = through_marker(conn)
    echoed = [m for m in after if m.get_type() == "PARAM_VALUE" and m.param_id == "MIS_TAKEOFF_ALT"]
    assert echoed and echoed[0].param_value == 5.0
    assert any(m.get_type() == "STATUSTEXT" and "MIS_TAKEOFF_ALT" in m.text for m in after)
    # unknown name: no PARAM_VALUE, a STATUSTEXT
    conn.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, mavlink.MAV_PARAM_TYPE_REAL32)
    after = through_marker(conn)
    assert not any(m.get_type() == "PARAM_VALUE" for m in after)
    assert any(m.get_type() == "STATUSTEXT" and "NO_SUCH_PARAM" in m.text for m in after)
    conn.mav.param_request_read_send(1, 1, b"NO_SUCH_PARAM", -1)
    assert not any(m.get_type() == "PARAM_VALUE" for m in through_marker(conn))
    # an integer sent byte-wise as MAVSDK, QGroundControl and MAVProxy do for PX4 (int32 3 in the float's bits),
    # C-cast (0 as 0.0), or as REAL32: each answered INT32 byte-wise
    for value, kind, stored in ((float_of(3), mavlink.MAV_PARAM_TYPE_INT32, 3), (0.0, mavlink.MAV_PARAM_TYPE_INT32, 0),
                                (2.0, mavlink.MAV_PARAM_TYPE_REAL32, 2)):
        conn.mav.param_set_send(1, 1, b"NAV_DLL_ACT", value, kind)
        answer = param_value(conn, "NAV_DLL_ACT")
        assert (answer.param_type, int32_of(answer.param_value)) == (mavlink.MAV_PARAM_TYPE_INT32, stored)
        assert vehicle.params["NAV_DLL_ACT"] == stored
    # -1 byte-wise is a NaN in the float field: decoded, and refused as out of range (not taken for NaN)
    conn.mav.param_set_send(1, 1, b"NAV_DLL_ACT", float_of(-1), mavlink.MAV_PARAM_TYPE_INT32)
    after = [m for m in through_marker(conn) if m.get_type() in ("PARAM_VALUE", "STATUSTEXT")]
    assert [int32_of(m.param_value) for m in after if m.get_type() == "PARAM_VALUE"] == [2]
    assert any(m.get_type() == "STATUSTEXT" and "got -1.0" in m.text for m in after), after


def float_of(n: int) -> float:
    """PX4's byte-wise encoding: the float whose bits are the int32 ``n``."""
    return struct.unpack("<f", struct.pack("<i", n))[0]


def int32_of(value: float) -> int:
    return struct.unpack("<i", struct.pack("<f", value))[0]


# ------------------------------------------------------------------------------------------------- the link
def test_gcs_heartbeat_feeds_the_link_loss_failsafe(station) -> None:
    conn, vehicle = station
    heard: list[float] = []
    original = vehicle.commander.gcs_heartbeat

    def recording() -> None:
        heard.append(time.monotonic())
        original()

    with vehicle.lock:
        vehicle.commander.gcs_heartbeat = recording  # type: ignore[method-assign]
    conn.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 0)  # another vehicle
    conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    # handled in order: once the station's heartbeat has been heard, the vehicle's before it has been dropped
    assert until(lambda: heard, 2.0)
    with vehicle.lock:
        assert len(heard) == 1


def test_a_client_writing_to_the_link_is_answered(station) -> None:
    _, vehicle = station
    client = mavutil.mavlink_connection(f"udpout:127.0.0.1:{vehicle.link.address[1]}", source_system=254)
    try:
        assert command(client, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION) == 0
        assert wait(client, "HEARTBEAT", 1.5) is not None  # streams now reach it too
        assert len(vehicle.link.peers) == 1  # the listening station has not written
    finally:
        client.close()


def test_malformed_datagrams_do_not_break_the_link(station) -> None:
    conn, vehicle = station
    address = vehicle.link.address
    good = conn.mav.command_long_encode(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 242, 0, 0, 0, 0, 0, 0).pack(conn.mav)
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    unknown_id = bytes([0xFD, 2, 0, 0, 0, 255, 190, 0x34, 0x12, 0x00, 1, 2, 0, 0])  # message 0x1234, no such
    truncated = bytes([0xFD, 200, 0, 0, 0, 255, 190, 76, 0, 0]) + b"\x00" * 20
    rng = random.Random(7)
    noise = [bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 300))) for _ in range(50)]
    for data in [bytes(bad_crc), unknown_id, truncated, b"", *noise]:
        conn.port.sendto(data, address)
    prefix = bytes(b for b in noise[0] if b not in (0xFD, 0xFE))  # no frame start that could swallow the next
    conn.port.sendto(prefix + good + noise[1], address)  # a good frame between noise is still read
    ack = wait(conn, "COMMAND_ACK", 1.0)
    assert ack is not None and ack.result == 0
    assert command(conn, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0  # and the link still works
    stats = vehicle.link.stats
    assert stats["bad_data"] > 0 and stats["unknown_id"] >= 1 and stats["truncated"] >= 1
    assert stats["errors"] == 0 and stats["handler_errors"] == 0


def test_signing() -> None:
    signed = listener()
    signed.setup_signing(KEY, sign_outgoing=True)
    vehicle = Vehicle([("127.0.0.1", port_of(signed))], signing_key=KEY)
    unsigned = mavutil.mavlink_connection(f"udpout:127.0.0.1:{vehicle.link.address[1]}", source_system=250)
    wrong = mavutil.mavlink_connection(f"udpout:127.0.0.1:{vehicle.link.address[1]}", source_system=251)
    wrong.setup_signing(bytes(32), sign_outgoing=True)
    try:
        heartbeat = wait(signed, "HEARTBEAT")
        assert heartbeat is not None and heartbeat.get_signed()
        assert command(signed, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
        assert command(unsigned, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0) is None
        assert command(wrong, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0) is None
        unsigned.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 9.0, mavlink.MAV_PARAM_TYPE_REAL32)
        unsigned.mav.mission_clear_all_send(1, 1, 0)
        # the signed station's request is answered after the unsigned frames before it have been dropped
        assert command(signed, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION) == 0
        assert vehicle.commander.armed and vehicle.params["MIS_TAKEOFF_ALT"] == 2.5
        # three unsigned frames, one with the wrong key: each counted once, in its kind
        assert (vehicle.link.stats["unsigned"], vehicle.link.stats["bad_signature"]) == (3, 1)
        assert len(vehicle.link.peers) == 1  # rejected senders are not streamed to
        unsigned.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)  # allowed
        assert wait(unsigned, "HEARTBEAT", 1.5) is not None
    finally:
        vehicle.close()
        for conn in (signed, unsigned, wrong):
            conn.close()


@pytest.mark.skipif(importlib.util.find_spec("mavsdk") is None, reason="MAVSDK-Python not installed")
def test_mavsdk_reads_and_sets_integer_parameters(station) -> None:
    # MAVSDK talks to a PX4 autopilot with byte-wise INT32 parameters: get_param_int / set_param_int work on the
    # integer ones (get_param_float on them is WRONG_TYPE, as with PX4) and the floats stay floats
    import asyncio

    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.param import ParamAsync

    _, vehicle = station

    async def scenario() -> dict[str, object]:
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(config) as sdk:
            await sdk.add_any_connection(f"udpout://127.0.0.1:{vehicle.link.address[1]}")
            drone = await sdk.first_autopilot(timeout_s=20.0)
            assert drone is not None
            params = ParamAsync(drone)
            got = {"NAV_DLL_ACT": await params.get_param_int("NAV_DLL_ACT")}
            await params.set_param_int("NAV_DLL_ACT", 3)
            got["after set"] = await params.get_param_int("NAV_DLL_ACT")
            got["MIS_TAKEOFF_ALT"] = await params.get_param_float("MIS_TAKEOFF_ALT")
            try:
                await params.get_param_float("EST_GROUND_TRUTH")
                got["float of an int"] = "accepted"
            except Exception as exc:  # MAVSDK's ParamError (its class lives in the sync plugin module)
                got["float of an int"] = str(exc).split(";")[0]
            every = await params.get_all_params()
            got["ints"] = sorted((p.name, p.value) for p in every.int_params)
            return got

    got = asyncio.run(asyncio.wait_for(scenario(), 60.0))
    assert got == {"NAV_DLL_ACT": 2, "after set": 3, "MIS_TAKEOFF_ALT": 2.5, "float of an int": "WRONG_TYPE",
                   "ints": [("EST_GROUND_TRUTH", 0), ("MAV_SYS_ID", 1), ("NAV_DLL_ACT", 3)]}
    assert vehicle.params["NAV_DLL_ACT"] == 3


# ------------------------------------------------------------------------------------------------- the client
def test_ground_station_watch_reports_the_flight() -> None:
    # GroundStation (the client fly uses) against the endpoint: the watch ends when the vehicle, armed once, is
    # disarmed, with the items reached in order and the STATUSTEXTs (chunks joined) it sent meanwhile
    vehicle = Vehicle([])
    long_text = "".join(f"{i:02d}" for i in range(40))  # 80 characters: two chunks
    try:
        with GroundStation(f"udpout:127.0.0.1:{vehicle.link.address[1]}") as client:
            client.wait_for_autopilot(ANSWER_S)  # our heartbeat made us a peer: the link now answers us
            result: list[FlightWatch] = []
            watcher = threading.Thread(target=lambda: result.append(client.watch(flown=lambda: True,
                                                                                 wall_limit_s=20.0)))
            watcher.start()
            with vehicle.lock:
                assert vehicle.commander.arm(True) == mavlink.MAV_RESULT_ACCEPTED
                vehicle.commander.events += [("item_reached", 1), ("item_reached", 2),
                                             ("statustext", (mavlink.MAV_SEVERITY_INFO, long_text))]
            assert until(lambda: not vehicle.commander.events, ANSWER_S)  # sent
            with vehicle.lock:
                assert vehicle.commander.arm(False) == mavlink.MAV_RESULT_ACCEPTED
            watcher.join(25.0)
    finally:
        vehicle.close()
    assert result, "the watch did not return"
    watched = result[0]
    assert watched.end is WatchEnd.LANDED_AND_DISARMED
    assert watched.items_reached == [1, 2] and watched.items_in_order
    assert (mavlink.MAV_SEVERITY_INFO, "armed") in watched.statustexts
    assert (mavlink.MAV_SEVERITY_INFO, long_text) in watched.statustexts


def test_ground_station_watch_gives_up_when_asked() -> None:
    vehicle = Vehicle([])
    try:
        with GroundStation(f"udpout:127.0.0.1:{vehicle.link.address[1]}") as client:
            client.wait_for_autopilot(ANSWER_S)
            calls: list[None] = []
            watched = client.watch(flown=lambda: True, give_up=lambda: len(calls.append(None) or calls) > 2)
    finally:
        vehicle.close()
    assert watched.end is WatchEnd.GIVEN_UP and watched.items_reached == [] and len(calls) == 3
