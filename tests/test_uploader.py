"""The mission uploader against a fake vehicle, over real loopback UDP and TCP sockets.

The fake vehicle (a thread, pymavlink) does on the wire what PX4's mavlink_mission does, minimally: HEARTBEAT
(autopilot PX4, system 1 component 1) every 50 ms; MISSION_COUNT -> MISSION_REQUEST_INT per item, re-requested
after 0.1 s without an answer -> MISSION_ACK; MISSION_REQUEST_LIST -> MISSION_COUNT, MISSION_REQUEST_INT ->
MISSION_ITEM_INT; COMMAND_LONG -> COMMAND_ACK.  Knobs make it lose, reject, alter or refuse things.
"""

from __future__ import annotations

import contextlib
import math
import os
import socket
import struct
import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable, Iterator

import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from xsf_sitl.wire.mission_file import Mission, MissionItem, load_mission  # noqa: E402
from xsf_sitl.commands.upload import main  # noqa: E402
from xsf_sitl.wire.mavlink import mode_flags  # noqa: E402
from xsf_sitl.wire.ground_station import UploadError, UploadTimeout, to_wire, upload_mission  # noqa: E402

mavlink = mavutil.mavlink
MISSIONS = Path(__file__).resolve().parents[1] / "missions"
GCS = (255, 190)
ARM, SET_MODE = mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_CMD_DO_SET_MODE
MISSION_FRAME, SPEED = mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_DO_CHANGE_SPEED
YAW_COMMANDS = (mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LAND, mavlink.MAV_CMD_NAV_TAKEOFF)


def quiet(_: str) -> None:
    """A log that drops progress lines."""


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class FakeVehicle(threading.Thread):
    """A minimal mission-protocol server (see the module docstring)."""

    def __init__(self, url: str, *, autopilot: int = mavlink.MAV_AUTOPILOT_PX4,
                 reject: Callable[[Any], int | None] | None = None, reject_count: int | None = None,
                 drop_items: int = 0, ignore_counts: int = 0,
                 mute_after_count: bool = False, legacy_requests: bool = False,
                 read_back: Callable[[dict], dict] | None = None, drop_home_line: bool = False,
                 command_results: dict[int, int] | None = None, mission_mode_after_s: float = 0.0) -> None:
        super().__init__(daemon=True)
        self.conn = mavutil.mavlink_connection(url, source_system=1, source_component=1)
        self.autopilot = autopilot
        self.reject = reject
        self.reject_count = reject_count
        self.drop_items = drop_items
        self.ignore_counts = ignore_counts
        self.mute_after_count = mute_after_count
        self.legacy_requests = legacy_requests
        self.read_back = read_back
        self.drop_home_line = drop_home_line
        self.command_results = command_results or {}
        self.mission_mode_after_s = mission_mode_after_s  # as PX4: AUTO.MISSION refused (but acked) so long after
        self.custom_mode = 0  # an upload
        self.current = -1  # MISSION_CURRENT seq
        self._accepted_at = 0.0
        self.received: list[Any] = []  # every message from the GCS
        self.stored: list[dict] = []  # the accepted mission, MISSION_ITEM_INT fields
        self.commands: list[tuple[int, list[float]]] = []
        self.download_acked = threading.Event()
        self.armed = False
        self.error: BaseException | None = None
        self._incoming: list[dict] | None = None
        self._expected = 0
        self._request_due = 0.0
        self._halt = threading.Event()

    def stop(self) -> None:
        self._halt.set()
        self.join(5.0)
        if self.error is not None:
            raise self.error

    def run(self) -> None:
        try:
            heartbeat_due = 0.0
            while not self._halt.is_set():
                now = time.monotonic()
                if now >= heartbeat_due:
                    base = mode_flags(self.armed)
                    self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, self.autopilot, base,
                                                 self.custom_mode, mavlink.MAV_STATE_STANDBY)
                    heartbeat_due = now + 0.05
                if self._incoming is not None and not self.mute_after_count and now >= self._request_due:
                    self._request(len(self._incoming))
                msg = self.conn.recv_match(blocking=True, timeout=0.01)
                if msg is not None and (msg.get_srcSystem(), msg.get_srcComponent()) == GCS:
                    self.received.append(msg)
                    self._handle(msg)
        except BaseException as exc:  # surfaced by stop()
            self.error = exc
        finally:
            self.conn.close()

    def _request(self, seq: int) -> None:
        send = self.conn.mav.mission_request_send if self.legacy_requests else self.conn.mav.mission_request_int_send
        send(*GCS, seq, mavlink.MAV_MISSION_TYPE_MISSION)
        self._request_due = time.monotonic() + 0.1

    def _ack(self, result: int) -> None:
        self.conn.mav.mission_ack_send(*GCS, result, mavlink.MAV_MISSION_TYPE_MISSION)
        self._incoming = None

    def _handle(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "MISSION_COUNT":
            if self.ignore_counts:
                self.ignore_counts -= 1
                return
            if self.reject_count is not None:
                self.conn.mav.mission_ack_send(*GCS, self.reject_count, mavlink.MAV_MISSION_TYPE_MISSION)
                return
            self._incoming, self._expected = [], msg.count
            if not self.mute_after_count:
                self._request(0)
        elif kind == "MISSION_ITEM_INT" and self._incoming is not None:
            if msg.seq != len(self._incoming):
                return  # out of sequence: dropped, the expected item is re-requested
            if self.drop_items:
                self.drop_items -= 1  # lost on the way: re-requested after the timeout
                return
            result = self.reject(msg) if self.reject else None
            if result is not None:
                self._ack(result)
                return
            self._incoming.append(msg.to_dict())
            if len(self._incoming) == self._expected:
                first = self._incoming[0]
                if self.drop_home_line and (first["frame"], first["command"]) == (0, 16):
                    self._incoming = [{**d, "seq": d["seq"] - 1} for d in self._incoming[1:]]
                self.stored = self._incoming
                self._accepted_at = time.monotonic()
                self._ack(mavlink.MAV_MISSION_ACCEPTED)
            else:
                self._request(len(self._incoming))
        elif kind == "MISSION_REQUEST_LIST":
            self.conn.mav.mission_count_send(*GCS, len(self.stored), mavlink.MAV_MISSION_TYPE_MISSION)
        elif kind == "MISSION_REQUEST_INT" and msg.seq < len(self.stored):
            d = dict(self.stored[msg.seq])
            if self.read_back:
                d = self.read_back(d)
            self.conn.mav.mission_item_int_send(*GCS, d["seq"], d["frame"], d["command"], 0, d["autocontinue"],
                                                d["param1"], d["param2"], d["param3"], d["param4"], d["x"],
                                                d["y"], d["z"], mavlink.MAV_MISSION_TYPE_MISSION)
        elif kind == "MISSION_ACK":
            self.download_acked.set()
        elif kind == "COMMAND_LONG":
            self.commands.append((msg.command, [msg.param1, msg.param2, msg.param3, msg.param4]))
            result = self.command_results.get(msg.command, mavlink.MAV_RESULT_ACCEPTED)
            if msg.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and result == mavlink.MAV_RESULT_ACCEPTED:
                self.armed = msg.param1 == 1
            if msg.command == mavlink.MAV_CMD_DO_SET_MODE and result == mavlink.MAV_RESULT_ACCEPTED and \
                    time.monotonic() - self._accepted_at >= self.mission_mode_after_s:
                self.custom_mode = int(msg.param2) << 16 | int(msg.param3) << 24
            self.conn.mav.command_ack_send(msg.command, result, 0, 0, *GCS)
        elif kind == "MISSION_SET_CURRENT":
            self.current = msg.seq
            self.conn.mav.mission_current_send(msg.seq)

    def count(self, kind: str, seq: int | None = None) -> int:
        """How many ``kind`` messages (with ``seq``) the GCS sent."""
        return sum(1 for m in self.received if m.get_type() == kind and (seq is None or m.seq == seq))


@contextlib.contextmanager
def vehicle(transport: str = "udp", **knobs: Any) -> Iterator[tuple[FakeVehicle, str]]:
    """A running fake vehicle and the uploader's URL for it: ``udp`` the vehicle sends to the GCS's port (PX4 SITL
    towards a ground station), ``udpout`` the GCS sends to the vehicle's port, ``tcp`` the GCS connects."""
    if transport == "tcp":
        port = free_port(socket.SOCK_STREAM)
        fake, url = FakeVehicle(f"tcpin:127.0.0.1:{port}", **knobs), f"tcp:127.0.0.1:{port}"
    elif transport == "udpout":
        port = free_port()
        fake, url = FakeVehicle(f"udpin:127.0.0.1:{port}", **knobs), f"udpout:127.0.0.1:{port}"
    else:
        port = free_port()
        fake, url = FakeVehicle(f"udpout:127.0.0.1:{port}", **knobs), f"udpin:127.0.0.1:{port}"
    fake.start()
    try:
        yield fake, url
    finally:
        fake.stop()


@pytest.mark.parametrize("name", ["urban_square", "vertical_ascent", "hover"])
@pytest.mark.parametrize("extension", [".waypoints", ".plan"])
def test_upload_and_verify_shipped_missions(name: str, extension: str) -> None:
    mission = load_mission(MISSIONS / f"{name}{extension}")
    with vehicle() as (fake, url):
        result = upload_mission(url, mission, timeout_s=5.0, log=quiet)
        assert fake.download_acked.wait(1.0)
    expected = mission.items_for_upload()
    assert result.verified and not result.started and result.items == tuple(expected)
    assert (result.system_id, result.component_id, result.autopilot) == (1, 1, "MAV_AUTOPILOT_PX4")
    assert len(fake.stored) == len(expected)
    assert fake.stored[0]["command"] == 22  # the home line is not sent
    for got, item in zip(fake.stored, expected):
        assert (got["seq"], got["frame"], got["command"]) == (item.seq, item.frame, item.command)
        if item.frame == mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT:
            assert (got["x"], got["y"]) == (round(item.x * 1e7), round(item.y * 1e7))
        assert abs(got["z"] - item.z) < 1e-6


@pytest.mark.parametrize("transport", ["udpout", "tcp"])
def test_keep_home_over_udpout_and_tcp(transport: str) -> None:
    """The home line goes as item 0 when kept; over udpout the vehicle only hears us through our heartbeat."""
    mission = load_mission(MISSIONS / "hover.waypoints")
    with vehicle(transport) as (fake, url):
        upload_mission(url, mission, timeout_s=5.0, log=quiet, skip_home=False)
    assert [d["command"] for d in fake.stored] == [16, 22, 19, 21]
    home = fake.stored[0]
    assert (home["frame"], home["x"], home["y"], home["z"]) == (0, 486172220, 24086110, 85.0)


def test_keep_home_to_a_vehicle_that_drops_the_home_line() -> None:
    lines: list[str] = []
    with vehicle(drop_home_line=True) as (fake, url):
        result = upload_mission(url, load_mission(MISSIONS / "hover.plan"), timeout_s=5.0, log=lines.append,
                                skip_home=False)
    assert result.verified and len(result.items) == 4 and [d["command"] for d in fake.stored] == [22, 19, 21]
    assert "the vehicle dropped the home line (item 0) and keeps its own home" in lines


def test_rejection_names_the_result_and_the_item() -> None:
    mission = load_mission(MISSIONS / "urban_square.plan")
    reject = lambda msg: mavlink.MAV_MISSION_UNSUPPORTED_FRAME if msg.seq == 2 else None  # noqa: E731
    with vehicle(reject=reject) as (fake, url):
        with pytest.raises(UploadError, match=r"rejected the mission at item 2 \(MAV_CMD_NAV_WAYPOINT, frame 3 "
                                              r"MAV_FRAME_GLOBAL_RELATIVE_ALT\): MAV_MISSION_UNSUPPORTED_FRAME"):
            upload_mission(url, mission, timeout_s=5.0, log=quiet)
    assert fake.stored == []


def test_rejected_count() -> None:
    with vehicle(reject_count=mavlink.MAV_MISSION_NO_SPACE) as (fake, url):
        with pytest.raises(UploadError, match=r"at MISSION_COUNT \(3 items\): MAV_MISSION_NO_SPACE \(.*\)$"):
            upload_mission(url, load_mission(MISSIONS / "hover.plan"), timeout_s=5.0, log=quiet)


def test_lost_item_is_sent_again_when_re_requested() -> None:
    mission = load_mission(MISSIONS / "urban_square.waypoints")
    with vehicle(drop_items=1) as (fake, url):
        result = upload_mission(url, mission, timeout_s=5.0, log=quiet)
    assert result.verified and len(fake.stored) == len(mission.items)
    assert fake.count("MISSION_ITEM_INT", seq=0) == 2


def test_lost_count_is_sent_again() -> None:
    with vehicle(ignore_counts=1) as (fake, url):
        upload_mission(url, load_mission(MISSIONS / "hover.plan"), timeout_s=5.0, log=quiet, retry_timeout_s=0.2)
    assert fake.count("MISSION_COUNT") == 2 and len(fake.stored) == 3


def test_legacy_mission_request_is_answered_with_mission_item_int() -> None:
    with vehicle(legacy_requests=True) as (fake, url):
        upload_mission(url, load_mission(MISSIONS / "vertical_ascent.plan"), timeout_s=5.0, log=quiet)
    assert fake.count("MISSION_ITEM_INT") >= 3 and fake.count("MISSION_ITEM") == 0 and len(fake.stored) == 3


def test_no_vehicle_times_out_within_the_timeout() -> None:
    start = time.monotonic()
    with pytest.raises(UploadTimeout, match=r"no HEARTBEAT from an autopilot \(component 1\) .* within 0.5 s"):
        upload_mission(f"udpin:127.0.0.1:{free_port()}", load_mission(MISSIONS / "hover.plan"), timeout_s=0.5,
                       log=quiet)
    assert time.monotonic() - start < 1.0


def test_silent_vehicle_after_count_times_out() -> None:
    with vehicle(mute_after_count=True) as (fake, url):
        with pytest.raises(UploadTimeout, match=r"no MISSION_REQUEST_INT answering MISSION_COUNT \(3 items\), "
                                                r"sent 6 times 0.05 s apart"):
            upload_mission(url, load_mission(MISSIONS / "hover.plan"), timeout_s=5.0, log=quiet,
                           retry_timeout_s=0.05)
    assert fake.count("MISSION_COUNT") == 6


def test_read_back_out_of_sequence_times_out() -> None:
    """A vehicle that always answers with the wrong item: the read-back gives up after its retries."""
    start = time.monotonic()
    with vehicle(read_back=lambda d: {**d, "seq": d["seq"] + 1}) as (fake, url):
        with pytest.raises(UploadTimeout, match=r"no MISSION_ITEM_INT 0 answering MISSION_REQUEST_INT "
                                                r"\(asked 6 times 0.25 s apart\)"):
            upload_mission(url, load_mission(MISSIONS / "hover.plan"), timeout_s=5.0, log=quiet)
    assert fake.count("MISSION_REQUEST_INT", seq=0) == 6 and time.monotonic() - start < 3.0


def test_verify_treats_frames_3_and_6_alike() -> None:
    def as_int_frame(d: dict) -> dict:
        return {**d, "frame": 6 if d["frame"] == 3 else d["frame"]}

    with vehicle(read_back=as_int_frame) as (fake, url):
        assert upload_mission(url, load_mission(MISSIONS / "urban_square.plan"), timeout_s=5.0, log=quiet).verified


def test_verify_accepts_what_px4_reads_back() -> None:
    """PX4 (mavlink_mission.cpp) answers frame 6 for 3 and keeps yaw as float32 radians wrapped to 0..2 pi."""
    def px4(d: dict) -> dict:
        f32 = lambda v: struct.unpack("<f", struct.pack("<f", v))[0]  # noqa: E731
        yaw = d["param4"]
        if d["command"] in YAW_COMMANDS and math.isfinite(yaw):
            yaw = f32(math.degrees(f32(math.radians(yaw) % (2 * math.pi))))
        return {**d, "frame": 6 if d["frame"] == 3 else d["frame"], "param4": yaw}

    mission = load_mission(MISSIONS / "urban_square.plan")
    items = [replace(i, param4=-90.0) if i.param4 == 270.0 else i for i in mission.items]  # read back as 270
    with vehicle(read_back=px4) as (fake, url):
        assert upload_mission(url, replace(mission, items=tuple(items)), timeout_s=5.0, log=quiet).verified
    assert [d["param4"] for d in fake.stored].count(-90.0) == 2


@pytest.mark.parametrize("change, message", [
    (lambda d: {**d, "z": d["z"] + 0.002} if d["seq"] == 3 else d,
     r"item 3 \(MAV_CMD_NAV_WAYPOINT, .*\) reads back with z 2\.552 instead of 2\.550"),
    (lambda d: {**d, "x": d["x"] + 2} if d["seq"] == 4 else d,
     r"item 4 .* reads back with latitude 48\.6173121 instead of 48\.6173119"),
    (lambda d: {**d, "param4": 45.0} if d["seq"] == 5 else d, r"item 5 .* param4 45\.0 instead of 180\.0"),
    (lambda d: {**d, "frame": 0} if d["seq"] == 0 else d, r"item 0 \(MAV_CMD_NAV_TAKEOFF.* frame 0 instead of 3"),
])
def test_verify_detects_differences(change: Callable[[dict], dict], message: str) -> None:
    with vehicle(read_back=change) as (fake, url):
        with pytest.raises(UploadError, match="verification failed: " + message):
            upload_mission(url, load_mission(MISSIONS / "urban_square.waypoints"), timeout_s=5.0, log=quiet)


def test_arm_and_start_px4() -> None:
    lines: list[str] = []
    with vehicle() as (fake, url):
        result = upload_mission(url, load_mission(MISSIONS / "hover.plan"), timeout_s=5.0, log=lines.append,
                                arm_and_start=True)
    assert result.started and fake.armed
    assert fake.commands == [(ARM, [1.0, 0.0, 0.0, 0.0]), (SET_MODE, [float(mode_flags(True)), 4.0, 4.0, 0.0])]
    assert lines[-1] == "mission started (DO_SET_MODE AUTO.MISSION)"


def test_start_waits_until_px4_offers_the_mission_mode() -> None:
    """PX4 acks DO_SET_MODE AUTO.MISSION but stays in hold for about a second after an upload (seen with a real
    PX4 SITL): the uploader asks again until the HEARTBEAT shows the mode, and restarts the mission at item 0."""
    lines: list[str] = []
    with vehicle(mission_mode_after_s=1.5) as (fake, url):
        upload_mission(url, load_mission(MISSIONS / "hover.plan"), timeout_s=5.0, log=lines.append,
                       arm_and_start=True, verify=False)
        assert fake.custom_mode == 4 << 16 | 4 << 24 and fake.current == 0
    assert [c for c, _ in fake.commands].count(SET_MODE) >= 2, fake.commands
    assert lines[-1] == "mission started (DO_SET_MODE AUTO.MISSION)"


def test_start_fails_when_the_mode_never_comes(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("xsf_sitl.wire.ground_station.MODE_TIMEOUT_S", 2.0)
    with vehicle(mission_mode_after_s=1e9) as (fake, url):
        with pytest.raises(UploadTimeout, match="did not enter it within 2 s .HEARTBEAT custom_mode 0x00000000"):
            upload_mission(url, load_mission(MISSIONS / "hover.plan"), timeout_s=5.0, log=quiet,
                           arm_and_start=True, verify=False)


def test_mission_start_when_do_set_mode_is_unsupported() -> None:
    with vehicle(command_results={SET_MODE: mavlink.MAV_RESULT_UNSUPPORTED}) as (fake, url):
        upload_mission(url, load_mission(MISSIONS / "hover.plan"), timeout_s=5.0, log=quiet, arm_and_start=True,
                       verify=False)
    assert [c for c, _ in fake.commands] == [ARM, SET_MODE, mavlink.MAV_CMD_MISSION_START]
    assert fake.commands[2][1][:2] == [0.0, 2.0]  # all three items
    assert fake.count("MISSION_REQUEST_LIST") == 0  # no verification asked


def test_refused_arming() -> None:
    with vehicle(command_results={ARM: mavlink.MAV_RESULT_DENIED}) as (fake, url):
        with pytest.raises(UploadError, match="vehicle rejected MAV_CMD_COMPONENT_ARM_DISARM: MAV_RESULT_DENIED"):
            upload_mission(url, load_mission(MISSIONS / "hover.plan"), timeout_s=5.0, log=quiet, arm_and_start=True)
    assert [c for c, _ in fake.commands] == [ARM]


def test_wire_encoding() -> None:
    item = MissionItem(0, 3, 16, 0, 1, 0.0, 0.0, 0.0, 0.0, 48.61722249, -2.40861151, 2.55)
    wire = to_wire(item)
    assert (wire.x, wire.y) == (486172225, -24086115) and abs(wire.z - 2.55) < 1e-6
    assert (to_wire(MissionItem(0, 1, 16, 0, 1, 0, 0, 0, 0, 1.25, -3.5, 2.0)).x, ) == (12500, )  # local: m * 1e4
    assert to_wire(MissionItem(0, MISSION_FRAME, SPEED, 0, 1, 1, 2, -1, 0, 7.0, 0.0, 0.0)).x == 7  # as is
    with pytest.raises(UploadError, match=r"item 0 \(MAV_CMD_DO_CHANGE_SPEED\): x = nan cannot be sent"):
        to_wire(MissionItem(0, MISSION_FRAME, SPEED, 0, 1, 1, 2, -1, 0, float("nan"), 0.0, 0.0))


def test_cli(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    with vehicle() as (fake, url):
        assert main([str(MISSIONS / "urban_square.waypoints"), "--connect", url, "--timeout", "5"]) == 0
    out = capsys.readouterr().out
    assert "uploaded 12 items from" in out and "(without the home line) to system 1 component 1" in out
    assert "verified by read-back" in out and "MAV_CMD_NAV_TAKEOFF" in out

    assert main([str(tmp_path / "missing.plan")]) == 2
    assert "missing.plan: cannot read" in capsys.readouterr().err

    with vehicle(command_results={ARM: mavlink.MAV_RESULT_TEMPORARILY_REJECTED}) as (fake, url):
        assert main([str(MISSIONS / "hover.plan"), "--connect", url, "--start", "--no-verify"]) == 2
    assert capsys.readouterr().err.strip().endswith("MAV_RESULT_TEMPORARILY_REJECTED")

    assert main([str(MISSIONS / "hover.plan"), "--connect", f"udpin:127.0.0.1:{free_port()}", "--timeout", "0.3"]) == 3
    err = capsys.readouterr().err
    assert err.startswith("upload_mission.py: timeout: no HEARTBEAT") and err.count("\n") == 1


def test_mission_without_home_uploads_its_items() -> None:
    items = load_mission(MISSIONS / "hover.plan").items
    with vehicle() as (fake, url):
        upload_mission(url, Mission(items, None, "memory"), timeout_s=5.0, log=quiet, skip_home=False)
    assert [d["seq"] for d in fake.stored] == [0, 1, 2]
