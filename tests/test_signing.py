"""MAVLink 2 signing on the built-in firmware's ground-station endpoint, against real pymavlink clients.

The firmware runs as its own process (``--signing-key FILE`` or ``XSF_SIGNING_KEY``) on a simulated XSF
(tests/firmware_rig.py).  Three stations write to its port: one signing with the key, one not signing, one signing
with another key.  The last two read without checking signatures, so that an answer sent to them would be seen:
their "no answer" is the firmware's doing, not their own filter.  A station that waits 0.5 s for an answer on
loopback (the firmware answers within one 4 ms cycle) has got none.

Every rejected frame is counted: SYS_STATUS errors_count3 (signing rejections) and the firmware's last lines.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from xsf_sitl.wire.mission_file import MissionItem
from xsf_sitl.wire.geodesy import DEFAULT_HOME

from .firmware_rig import (
    ANSWER_S,
    ROOT,
    FirmwareRig,
    command,
    drain,
    mavlink,
    station,
    sys_status,
    wait,
)

KEY = bytes(range(1, 33))
OTHER_KEY = bytes(32)
NO_ANSWER_S = 0.5  # loopback, the firmware answers within a cycle (4 ms sim, a few ms wall): 0.5 s is silence
LAT, LON = DEFAULT_HOME.latitude_deg, DEFAULT_HOME.longitude_deg
MISSION = [MissionItem(0, 3, 22, 1, 1, 0.0, 0.0, 0.0, float("nan"), LAT, LON, 2.5),
           MissionItem(1, 3, 21, 0, 1, 0.0, 0.0, 0.0, float("nan"), LAT, LON, 0.0)]


def signer(conn, key: bytes, system: int, component: int = 190) -> mavlink.MAVLink:
    """A MAVLink object that writes frames signed with ``key`` through ``conn``'s socket and, as ``conn.mav``,
    reads every frame whatever its signature (allow_unsigned_callback: all)."""
    encoder = mavlink.MAVLink(conn, system, component)
    encoder.robust_parsing = True
    encoder.signing.secret_key = key
    encoder.signing.sign_outgoing = True
    encoder.signing.allow_unsigned_callback = lambda _mav, _msg_id: True
    encoder.signing.timestamp = int((time.time() - 1420070400) * 100_000)
    return encoder


def upload(conn, items: list[MissionItem], timeout: float) -> int | None:
    """MISSION_COUNT, then each requested MISSION_ITEM_INT; the MISSION_ACK result, None if the firmware is silent."""
    conn.mav.mission_count_send(1, 1, len(items), 0)
    while (msg := wait(conn, ["MISSION_REQUEST_INT", "MISSION_ACK"], timeout)) is not None:
        if msg.get_type() == "MISSION_ACK":
            return msg.type
        i = items[msg.seq]
        conn.mav.mission_item_int_send(1, 1, i.seq, i.frame, i.command, i.current, i.autocontinue, i.param1,
                                       i.param2, i.param3, i.param4, round(i.x * 1e7), round(i.y * 1e7), i.z, 0)
    return None


def mission_count(conn, timeout: float = ANSWER_S) -> int | None:
    conn.mav.mission_request_list_send(1, 1, 0)
    msg = wait(conn, "MISSION_COUNT", timeout)
    return None if msg is None else msg.count


def param(conn, name: str, value: float | None = None, timeout: float = ANSWER_S) -> float | None:
    """PARAM_SET (``value`` given) or PARAM_REQUEST_READ -> the PARAM_VALUE's value, None if none came."""
    if value is None:
        conn.mav.param_request_read_send(1, 1, name.encode(), -1)
    else:
        conn.mav.param_set_send(1, 1, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32)
    msg = wait(conn, "PARAM_VALUE", timeout, lambda m: m.param_id == name)
    return None if msg is None else msg.param_value


def traffic(conn, timeout: float) -> dict[str, object]:
    """A command, a parameter read and write, a mission upload and download: what each got back within
    ``timeout``.  The frames it sends that need a signature: 1 + 1 + 1 + 1 (MISSION_COUNT; items only if
    requested) + 1."""
    return {"command": command(conn, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                               timeout=timeout),
            "read": param(conn, "MPC_XY_CRUISE", timeout=timeout),
            "set": param(conn, "MIS_TAKEOFF_ALT", 3.0, timeout=timeout),
            "upload": upload(conn, MISSION, timeout), "count": mission_count(conn, timeout)}


SILENT = {"command": None, "read": None, "set": None, "upload": None, "count": None}
FRAMES_PER_TRAFFIC = 5


@pytest.fixture(scope="module")
def key_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("signing") / "key.hex"
    path.write_text(KEY.hex() + "\n")
    return path


@pytest.fixture(scope="module")
def rig(key_file: Path) -> Iterator[FirmwareRig]:
    with FirmwareRig(["--signing-key", str(key_file)]) as rig:
        rig.wait_ready()
        yield rig


def test_only_the_signed_station_is_answered(rig: FirmwareRig) -> None:
    signed = station(f"udpout:127.0.0.1:{rig.gcs_port}", KEY, system=255)
    unsigned = station(f"udpout:127.0.0.1:{rig.gcs_port}", system=250)
    wrong = station(f"udpout:127.0.0.1:{rig.gcs_port}", system=251)
    wrong.mav = signer(wrong, OTHER_KEY, 251)  # sends with the other key, reads without checking
    try:
        before = sys_status(signed).errors_count3
        assert traffic(unsigned, NO_ANSWER_S) == SILENT
        assert traffic(wrong, NO_ANSWER_S) == SILENT
        # the signed station gets every answer, each signed with the key (its connection checks them); first the
        # telemetry that piled up on its socket during the 5 s above (at the simulation's speed, thousands of signed
        # frames on a loaded machine), so that parsing it does not eat the answer's time-out
        drain(signed)
        answers = traffic(signed, ANSWER_S)
        assert answers == {"command": mavlink.MAV_RESULT_ACCEPTED, "read": pytest.approx(2.0), "set": 3.0,
                           "upload": mavlink.MAV_MISSION_ACCEPTED, "count": 2}
        heartbeat = wait(signed, "HEARTBEAT", ANSWER_S)
        assert heartbeat is not None and heartbeat.get_signed()
        # the rejected traffic changed nothing: parameter as the signed station set it, its mission
        assert param(signed, "MIS_TAKEOFF_ALT") == 3.0 and mission_count(signed) == 2
        # arming, unsigned and wrongly signed: refused; the signed station sees the vehicle still disarmed
        assert command(unsigned, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=NO_ANSWER_S) is None
        assert command(wrong, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=NO_ANSWER_S) is None
        drain(signed)
        heartbeat = wait(signed, "HEARTBEAT", ANSWER_S)
        assert heartbeat is not None and not heartbeat.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        drain(unsigned)
        assert wait(unsigned, "HEARTBEAT", 1.2) is None  # rejected senders are not streamed to
        # every rejected frame counted, exactly: two stations x (traffic + arm)
        status = sys_status(signed)
        assert status.errors_count3 - before == 2 * (FRAMES_PER_TRAFFIC + 1)
        assert status.errors_comm == status.errors_count3  # nothing else was dropped
        # heartbeats may come unsigned: the station is then streamed to (discovery), but still not answered
        unsigned.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        assert wait(unsigned, "HEARTBEAT", ANSWER_S) is not None
        assert command(unsigned, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION,
                       timeout=NO_ANSWER_S) is None
        assert sys_status(signed).errors_count3 - status.errors_count3 == 1  # the command; not the heartbeat
    finally:
        for conn in (signed, unsigned, wrong):
            conn.close()


def test_replayed_and_forged_frames_are_rejected(rig: FirmwareRig) -> None:
    signed = station(f"udpout:127.0.0.1:{rig.gcs_port}", KEY, system=245)
    forger = station(f"udpout:127.0.0.1:{rig.gcs_port}", system=246)
    try:
        before = sys_status(signed).errors_count3
        # replay: the signed station's own frame sent a second time
        frame = signed.mav.command_long_encode(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                               mavlink.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0).pack(signed.mav)
        acks = []
        for timeout in (ANSWER_S, NO_ANSWER_S):
            signed.write(frame)
            acks.append(wait(signed, "COMMAND_ACK", timeout))
        assert acks[0] is not None and acks[1] is None
        # forgery: the signed station's stream (link 0, system 245, component 190) with the wrong key and a
        # timestamp a year ahead.  Rejected, and it must not move the stream's clock: the real station's next
        # frame (timestamp now) is still accepted.  (pymavlink's own check records the timestamp first.)
        forged = signer(forger, OTHER_KEY, 245)
        forged.signing.timestamp += 365 * 86400 * 100_000
        forged.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        assert wait(forger, "COMMAND_ACK", NO_ANSWER_S) is None
        assert command(signed, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION,
                       timeout=ANSWER_S) == 0
        assert sys_status(signed).errors_count3 - before == 2  # the replay and the forgery
    finally:
        signed.close()
        forger.close()


def test_rejections_are_in_the_exit_summary(key_file: Path) -> None:
    # SIGTERM: the firmware's last lines give the counts by kind
    with FirmwareRig(["--signing-key", str(key_file)]) as rig:
        rig.wait_ready()
        unsigned = station(f"udpout:127.0.0.1:{rig.gcs_port}", system=250)
        for _ in range(3):
            unsigned.mav.param_request_list_send(1, 1)
        signed = station(f"udpout:127.0.0.1:{rig.gcs_port}", KEY)
        assert sys_status(signed).errors_count3 == 3
        unsigned.close()
        signed.close()
        assert rig.stop() == 0
    assert re.search(r"^gcs: \d+ messages received in \d+ datagrams, \d+ sent; dropped 3: unsigned \(signing on\) 3$",
                     rig.output, re.MULTILINE), rig.output
    assert "firmware: MAVLink 2 signing on (--signing-key" in rig.output
    assert rig.output.rstrip().endswith("firmware: ended: stopped"), rig.output


def test_key_from_the_environment() -> None:
    with FirmwareRig(env={"XSF_SIGNING_KEY": KEY.hex().upper()}) as rig:
        rig.wait_ready()
        signed = station(f"udpout:127.0.0.1:{rig.gcs_port}", KEY)
        unsigned = station(f"udpout:127.0.0.1:{rig.gcs_port}", system=250)
        try:
            assert command(unsigned, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION,
                       timeout=NO_ANSWER_S) is None
            assert param(signed, "NAV_ACC_RAD") == pytest.approx(0.5)
        finally:
            signed.close()
            unsigned.close()
    assert "signing on (XSF_SIGNING_KEY)" in rig.output


def test_raw_32_byte_key_file(tmp_path: Path) -> None:
    key = b"\n" * 4 + bytes(range(200, 228))  # white space at the start is part of a raw key, not stripped
    path = tmp_path / "key.bin"
    path.write_bytes(key)
    with FirmwareRig(["--signing-key", str(path)]) as rig:
        rig.wait_ready()
        signed = station(f"udpout:127.0.0.1:{rig.gcs_port}", key)
        try:
            assert param(signed, "NAV_ACC_RAD") == pytest.approx(0.5)
        finally:
            signed.close()


def run_firmware(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    """The firmware with arguments that stop it before it needs a simulator."""
    return subprocess.run([sys.executable, "-m", "firmware_bridge.firmware", "--hil", "udp:127.0.0.1:1", *args],
                          cwd=ROOT, capture_output=True, text=True, timeout=60, check=False,
                          env={**os.environ, "XSF_SIGNING_KEY": "", **(env or {})})


LENGTH = "a MAVLink 2 signing key is 32 bytes or 64 hex digits, "


@pytest.mark.parametrize(("content", "message"), [
    (None, "cannot read: No such file or directory"),
    (bytes(31), LENGTH + "found 31 bytes"),
    (bytes(32) + b"\n", LENGTH + "found 33 bytes"),  # a raw key is taken as it is: no stripping
    (b"g" * 64, LENGTH + "found 64 bytes"),
    (b"", LENGTH + "found 0 bytes"),
], ids=["missing", "31-bytes", "33-bytes", "64-not-hex", "empty"])
def test_bad_key_file_is_one_clear_error(tmp_path: Path, content: bytes | None, message: str) -> None:
    path = tmp_path / "key"
    if content is not None:
        path.write_bytes(content)
    proc = run_firmware("--signing-key", str(path))
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.splitlines() == [f"firmware: error: --signing-key {path}: {message}"], proc.stderr


@pytest.mark.parametrize(("value", "message"), [
    ("abcd", "found 4 characters"), ("x" * 64, "found 64 characters that are not all hex digits")])
def test_bad_key_in_the_environment_is_one_clear_error(value: str, message: str) -> None:
    proc = run_firmware(env={"XSF_SIGNING_KEY": value})
    assert proc.returncode == 2
    assert proc.stderr.splitlines() == [
        f"firmware: error: XSF_SIGNING_KEY: a MAVLink 2 signing key is 64 hex digits, {message}"], proc.stderr


def test_serve_gives_its_signing_key_to_the_builtin_firmware(key_file: Path) -> None:
    # serve --signing-key FILE (no XSF_SIGNING_KEY in its environment): the firmware it starts answers the signed
    # station and drops the unsigned one's commands
    import queue
    import signal
    import threading

    env = {k: v for k, v in os.environ.items() if k != "XSF_SIGNING_KEY"}
    proc = subprocess.Popen([sys.executable, "-m", "xsf_sitl", "serve", "--autopilot", "builtin", "--model", "rigid",
                             "--duration", "120", "--gcs-port", "0", "--gcs-output", "none",
                             "--signing-key", str(key_file)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)
    lines: queue.Queue[str] = queue.Queue()
    reader = threading.Thread(target=lambda: [lines.put(line) for line in proc.stdout], daemon=True)
    reader.start()
    signed = unsigned = None
    try:
        port, seen, deadline = None, [], time.monotonic() + 90.0  # ready in seconds (kernels compiled by conftest)
        while port is None and time.monotonic() < deadline and proc.poll() is None:
            try:
                seen.append(lines.get(timeout=1.0))
            except queue.Empty:
                continue
            found = re.search(r"listens on UDP 127\.0\.0\.1:(\d+)$", seen[-1].rstrip())
            port = None if found is None else int(found.group(1))
        assert port is not None, (seen, proc.poll())
        signed = station(f"udpout:127.0.0.1:{port}", KEY, system=255)
        unsigned = station(f"udpout:127.0.0.1:{port}", system=250)
        assert command(unsigned, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=NO_ANSWER_S) is None
        assert command(signed, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                       timeout=ANSWER_S) == mavlink.MAV_RESULT_ACCEPTED
        drain(signed)
        heartbeat = wait(signed, "HEARTBEAT", ANSWER_S)
        assert heartbeat is not None and heartbeat.get_signed()
        assert not heartbeat.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED  # the unsigned arming was dropped
        assert sys_status(signed).errors_count3 >= 1
    finally:
        for conn in (signed, unsigned):
            if conn is not None:
                conn.close()
        proc.send_signal(signal.SIGINT)
        proc.wait(30)
        reader.join(5.0)
    while not lines.empty():
        seen.append(lines.get())
    assert any(f"firmware: MAVLink 2 signing on (--signing-key {key_file}" in line for line in seen), seen


@pytest.mark.parametrize("autopilot, key, message", [
    ("px4", None, "--signing-key is for --autopilot builtin"),
    ("builtin", "missing.hex", "--signing-key missing.hex: cannot read"),
], ids=["px4", "missing-file"])
def test_serve_signing_key_errors_are_one_line(key_file: Path, tmp_path: Path, autopilot: str, key: str | None,
                                               message: str) -> None:
    proc = subprocess.run([sys.executable, "-m", "xsf_sitl", "serve", "--autopilot", autopilot, "--signing-key",
                           key or str(key_file)], capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"xsf-sitl: error: {message}"), lines
    assert proc.stdout == ""
