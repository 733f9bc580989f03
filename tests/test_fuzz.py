"""Fuzzing the two MAVLink endpoints over real loopback sockets with hypothesis.

Inputs (``cases``): valid frames of any message of the dialect built with pymavlink's encoder, their fields drawn
over the whole range of their types (NaN, infinities, 3.4e38, denormals; MAVLink 1 and 2), and the same frames
truncated, with a corrupted CRC, re-framed with a payload longer than the message's (valid CRC: what a newer
dialect's extension fields look like), MAVLink 2 frames with a message id the dialect does not have, random bytes
and 64 KB datagrams; commands for other systems; absurd actuator values; duplicated and out-of-order
MISSION_ITEM_INT during an upload.

Targets and the property checked after each batch (one hypothesis example):

- the HIL endpoint (``SitlVehicle``, rigid model, lockstep, UDP and TCP) driven by the PX4-like test autopilot
  (tests/px4_autopilot.py): it keeps stepping (sim time advances), answers the autopilot's valid
  SET_MESSAGE_INTERVAL (HIL_STATE_QUATERNION in every frame after it), and every frame sent is accounted for in
  its counts: accepted, or dropped by kind.  TCP is a byte stream: a truncated frame or random bytes can swallow
  the frames after them (PX4's parser does the same), so there only a lower bound holds for those batches.
- the ground-station endpoint (``GroundStationLink`` polled in a thread, as tests/test_gcs.py runs it): the same
  accounting, exact (every datagram is parsed on its own), no handler ever raises, and it answers COMMAND_LONG
  with COMMAND_ACK and PARAM_REQUEST_READ with PARAM_VALUE afterwards.  The firmware process (tests/firmware_rig.py)
  gets a shorter run, its counts read from SYS_STATUS, its simulated clock from ATTITUDE.
- a mission upload that gets duplicated, out-of-order and foreign items between the right ones ends ACCEPTED with
  exactly the mission sent.

Examples per test: the defaults below, or ``XSF_FUZZ_EXAMPLES`` (e.g. 5000, a long run).  The number of cases
tried is reported at the end of the pytest output ("fuzz: ...").
"""

from __future__ import annotations

import itertools
import math
import os
import queue
import socket
import struct
import threading
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from firmware_bridge.gcs import MAX_BACKLOG, MAX_MESSAGES_PER_POLL, PARAMS_PER_POLL  # noqa: E402
from firmware_bridge.hil_link import SensorFrame  # noqa: E402
from xsf_sitl.wire.mission_file import MissionItem  # noqa: E402
from firmware_bridge.params import SPECS  # noqa: E402
from xsf_sitl.wire.geodesy import DEFAULT_HOME  # noqa: E402
from xsf_sitl.wire.hil import EXCHANGE_PERIOD_S  # noqa: E402
from xsf_sitl.vehicle import default_vehicle_path, load_vehicle  # noqa: E402

from .firmware_rig import ANSWER_S, FirmwareRig, Served, serve_autopilot, station, sys_status  # noqa: E402
from .px4_autopilot import Px4LikeAutopilot  # noqa: E402
from .helpers import Vehicle, collect, command, listener, port_of, same_item, until, wait  # noqa: E402

M = mavlink2
EXAMPLES = int(os.environ.get("XSF_FUZZ_EXAMPLES", "0"))
TRIED: Counter[str] = Counter()  # cases (frames or datagrams) sent, per target; reported in the terminal summary
EXAMPLES_RUN: Counter[str] = Counter()


def fuzz_settings(default_examples: int) -> settings:
    """Bounded examples (``XSF_FUZZ_EXAMPLES`` overrides), no deadline (sockets), no example database."""
    return settings(max_examples=EXAMPLES or default_examples, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                           HealthCheck.filter_too_much])


class _Report:
    """A pytest plugin registered by this module: one summary line with the cases tried."""

    def pytest_terminal_summary(self, terminalreporter: Any) -> None:
        if not EXAMPLES_RUN:
            return
        per = ", ".join(f"{name} {EXAMPLES_RUN[name]} examples / {TRIED[name]} cases" for name in sorted(EXAMPLES_RUN))
        terminalreporter.write_line(f"fuzz: {sum(TRIED.values())} cases tried in {sum(EXAMPLES_RUN.values())} "
                                    f"examples ({per}); XSF_FUZZ_EXAMPLES={EXAMPLES or 'default'}")


@pytest.fixture(scope="module", autouse=True)
def report(request: pytest.FixtureRequest) -> None:
    if not request.config.pluginmanager.has_plugin("xsf-fuzz-report"):
        request.config.pluginmanager.register(_Report(), "xsf-fuzz-report")


# ------------------------------------------------------------------------------------------------ strategies
INT_RANGES = {"int8_t": (-2**7, 2**7 - 1), "uint8_t": (0, 2**8 - 1), "int16_t": (-2**15, 2**15 - 1),
              "uint16_t": (0, 2**16 - 1), "int32_t": (-2**31, 2**31 - 1), "uint32_t": (0, 2**32 - 1),
              "int64_t": (-2**63, 2**63 - 1), "uint64_t": (0, 2**64 - 1)}
ALL_TYPES = sorted(M.mavlink_map.values(), key=lambda cls: cls.id)
TYPES = {cls.msgname: cls for cls in ALL_TYPES}
UINT8_FIELD_TARGETS = ("target_system", "target_component")


def _scalar(kind: str) -> st.SearchStrategy:
    if kind == "float":
        return st.floats(width=32)  # NaN, infinities, +-3.4e38, denormals, -0.0 among them
    if kind == "double":
        return st.floats()
    low, high = INT_RANGES[kind]
    return st.integers(low, high)


def _field(cls: type, name: str, kind: str) -> st.SearchStrategy:
    length = cls.array_lengths[cls.ordered_fieldnames.index(name)]
    if kind == "char":
        return st.binary(max_size=max(length, 1))
    if length:
        return st.lists(_scalar(kind), min_size=length, max_size=length)
    return _scalar(kind)


@st.composite
def message(draw: st.DrawFn, types: Sequence[type] = tuple(ALL_TYPES),
            fixed: dict[str, st.SearchStrategy] | None = None) -> M.MAVLink_message:
    """A message of one of ``types`` with every field drawn over its type's range (``fixed``: strategies for
    some fields)."""
    cls = draw(st.sampled_from(types))
    fixed = fixed or {}
    values = [draw(fixed[name] if name in fixed else _field(cls, name, kind))
              for name, kind in zip(cls.fieldnames, cls.fieldtypes)]
    return cls(*values)


@dataclass(frozen=True)
class Case:
    """Bytes to send (one datagram) and how the endpoint must account for them: ``counts`` of frames per bucket,
    "accepted", "bad_data" (CRC or framing), "truncated", "unknown_id"; or "noise" (random bytes: at least one
    frame's worth of something, no defined number)."""

    data: bytes
    counts: Counter[str]
    what: str

    def messages(self) -> list[M.MAVLink_message]:
        """What the frames that should be accepted say (decoded by pymavlink on their own)."""
        if not self.counts["accepted"]:
            return []
        parser = M.MAVLink(None, 0, 0)
        parser.robust_parsing = True
        return [m for m in parser.parse_buffer(self.data) or [] if m.get_type() != "BAD_DATA"]


def _encoder(draw: st.DrawFn) -> M.MAVLink:
    encoder = M.MAVLink(None, draw(st.integers(0, 255)), draw(st.integers(0, 255)))
    encoder.seq = draw(st.integers(0, 255))
    return encoder


def _frame(draw: st.DrawFn, msg: M.MAVLink_message) -> bytes:
    """``msg`` packed as MAVLink 1 or 2, sometimes signed with a random key (nobody here checks signatures)."""
    v1 = type(msg).id < 256 and draw(st.booleans())  # (msg.id may be a field: AIRSPEED has one)
    encoder = _encoder(draw)
    if not v1 and draw(st.integers(0, 9)) == 0:
        encoder.signing.secret_key = draw(st.binary(min_size=32, max_size=32))
        encoder.signing.sign_outgoing = True
        encoder.signing.link_id = draw(st.integers(0, 255))
    return msg.pack(encoder, force_mavlink1=v1)


def reframe(frame: bytes, payload: bytes, crc_extra: int) -> bytes:
    """An unsigned frame with another payload and a valid CRC."""
    header = bytearray(frame[:10 if frame[0] == 0xFD else 6])
    header[1] = len(payload)
    body = bytes(header) + payload
    crc = M.x25crc(body[1:])
    crc.accumulate(bytes([crc_extra]))
    return body + struct.pack("<H", crc.crc)


def _one(bucket: str) -> Counter[str]:
    return Counter({bucket: 1})


@st.composite
def case(draw: st.DrawFn, messages: st.SearchStrategy | None = None) -> Case:
    """One datagram's worth of fuzz (see the module docstring)."""
    kind = draw(st.sampled_from(["valid", "valid", "truncated", "crc", "oversized", "unknown", "noise", "huge"]))
    if kind == "noise":
        return Case(draw(st.binary(min_size=1, max_size=600)), _one("noise"), kind)
    if kind == "unknown":
        msg_id = draw(st.integers(0, 2**24 - 1).filter(lambda i: i not in M.mavlink_map))
        payload = draw(st.binary(min_size=1, max_size=255))
        head = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, draw(st.integers(0, 255)),
                           draw(st.integers(0, 255)), draw(st.integers(0, 255)), msg_id & 0xFFFF, msg_id >> 16)
        return Case(head + payload + draw(st.binary(min_size=2, max_size=2)), _one("unknown_id"), f"msgid {msg_id}")
    msg = draw(messages if messages is not None else message())
    frame = _frame(draw, msg)
    name = msg.get_type()
    signed = frame[0] == 0xFD and frame[2] & M.MAVLINK_IFLAG_SIGNED
    if kind == "valid" or (kind in ("crc", "oversized") and signed):
        return Case(frame, _one("accepted"), f"valid {name}")
    if kind == "truncated":
        return Case(frame[:draw(st.integers(1, len(frame) - 1))], _one("truncated"), f"truncated {name}")
    if kind == "crc":
        crc = struct.unpack("<H", frame[-2:])[0] ^ draw(st.integers(1, 0xFFFF))
        return Case(frame[:-2] + struct.pack("<H", crc), _one("bad_data"), f"bad CRC {name}")
    payload = frame[10 if frame[0] == 0xFD else 6:-2]
    if kind == "oversized":
        extra = draw(st.binary(min_size=1, max_size=255 - len(payload))) if len(payload) < 255 else b""
        return Case(reframe(frame, payload + extra, msg.crc_extra), _one("accepted"), f"oversized {name}")
    # huge: a datagram of up to 64 KB, this frame over and over after a run of bytes that are no frame start; not
    # more frames than the ground-station link's backlog holds with the rest of a batch (its overload: test_flood)
    noise = bytes(b for b in draw(st.binary(max_size=32)) if b not in (0xFD, 0xFE))
    copies = min((65507 - len(noise)) // len(frame), MAX_BACKLOG - 64)
    return Case(noise + frame * copies, Counter(accepted=copies, bad_data=1 if noise else 0), f"huge {name}")



def batches(messages: st.SearchStrategy | None = None) -> st.SearchStrategy:
    """Up to 8 datagrams, at most one of them 64 KB (a few would overflow the receiver's socket buffer, 208 KB by
    default on Linux: a loss in the kernel, not the endpoint's)."""
    return st.lists(case(messages), min_size=1, max_size=8).filter(
        lambda cases: sum(c.what.startswith("huge") for c in cases) <= 1)


def expected_counts(cases: Sequence[Case]) -> Counter[str]:
    total: Counter[str] = Counter()
    for c in cases:
        total.update(c.counts)
    return total


BUCKETS = ("accepted", "bad_data", "truncated", "unknown_id")


def accounted(delta: Counter[str], cases: Sequence[Case], stream: bool = False) -> bool:
    """Every frame sent is in its bucket, exactly; with noise in the batch, at least so and at least one more per
    noise datagram.  On a byte stream (``stream``) a truncated frame or noise may swallow what follows (as in any
    MAVLink parser): then only "something was counted"."""
    expected = expected_counts(cases)
    noise = expected.pop("noise", 0)
    if stream and (noise or expected["truncated"]):
        return sum(delta[k] for k in BUCKETS) >= 1
    if not noise:
        return all(delta[k] == expected[k] for k in BUCKETS)
    return (all(delta[k] >= expected[k] for k in BUCKETS)
            and sum(delta[k] for k in BUCKETS) >= sum(expected.values()) + noise)


def record(target: str, cases: int) -> None:
    """One example with ``cases`` datagrams (or mission items) sent to ``target``."""
    EXAMPLES_RUN[target] += 1
    TRIED[target] += cases


# ------------------------------------------------------------------------------------------------ ground station
# the messages GroundStationLink handles (its module docstring); a handled message for another system or component
# is dropped as "other_target"
GCS_HANDLED = ("HEARTBEAT", "COMMAND_LONG", "COMMAND_INT", "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM",
               "MISSION_REQUEST_LIST", "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "MISSION_CLEAR_ALL",
               "MISSION_SET_CURRENT", "PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET")
GCS_MESSAGES = st.one_of(message([TYPES[name] for name in GCS_HANDLED]), message())
OWN = (1, 1)  # the firmware's system and component


def other_target(cases: Sequence[Case], own: tuple[int, int] = OWN) -> int:
    """How many of the accepted frames the endpoint must drop as meant for another system or component."""
    def foreign(m: M.MAVLink_message) -> bool:
        return (getattr(m, "target_system", 0) not in (0, own[0])
                or getattr(m, "target_component", 0) not in (0, own[1]))
    return sum(1 for c in cases for m in c.messages()
               if m.get_type() in GCS_HANDLED and (m.get_srcSystem(), m.get_srcComponent()) != own and foreign(m))


def gcs_buckets(stats: Counter[str]) -> Counter[str]:
    return Counter(accepted=stats["received"] + stats["own_echo"], bad_data=stats["bad_data"],
                   truncated=stats["truncated"], unknown_id=stats["unknown_id"])


@pytest.fixture(scope="module")
def gcs() -> Iterator[tuple[Vehicle, Any, socket.socket]]:
    """(vehicle, ground station, fuzzing socket): the station has heard the vehicle."""
    conn = listener()
    vehicle = Vehicle([("127.0.0.1", port_of(conn))])
    assert wait(conn, "HEARTBEAT") is not None
    fuzzer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    yield vehicle, conn, fuzzer
    fuzzer.close()
    vehicle.close()
    conn.close()


def answers(conn: Any) -> bool:
    """COMMAND_LONG -> COMMAND_ACK and PARAM_REQUEST_READ -> PARAM_VALUE (two frames from the station)."""
    if command(conn, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION, timeout=ANSWER_S) != 0:
        return False
    conn.mav.param_request_read_send(1, 1, b"MPC_XY_CRUISE", -1)
    return wait(conn, "PARAM_VALUE", ANSWER_S, lambda m: m.param_id == "MPC_XY_CRUISE") is not None


@fuzz_settings(60)
@given(batch=batches(GCS_MESSAGES))
def test_ground_station_endpoint_accounts_for_every_frame(gcs, batch: list[Case]) -> None:
    vehicle, conn, fuzzer = gcs
    stats = vehicle.link.stats
    before, targets_before = gcs_buckets(stats), stats["other_target"]
    for c in batch:
        fuzzer.sendto(c.data, vehicle.link.address)
    record("gcs", len(batch))
    # answered afterwards; the link reads its socket in arrival order, so the batch has been handled by then
    assert answers(conn)
    delta = gcs_buckets(stats) - before
    delta["accepted"] -= 2  # the two requests
    assert accounted(delta, batch), (delta, expected_counts(batch), [c.what for c in batch])
    if not expected_counts(batch)["noise"]:
        assert stats["other_target"] - targets_before == other_target(batch)
    assert stats["errors"] == 0 and stats["handler_errors"] == 0, vehicle.logs[-5:]  # nothing raised


def test_flood_is_bounded() -> None:
    # One 64 KB datagram of 5039 PARAM_REQUEST_LIST (13-byte frames): the backlog takes MAX_BACKLOG, the rest is
    # dropped and counted; the requests are handled 256 per poll, each restarting the one parameter list (as PX4
    # does), sent 8 per poll: about a hundred PARAM_VALUEs instead of 5039 x 32; and the link still answers.
    conn = listener()
    vehicle = Vehicle([("127.0.0.1", port_of(conn))])
    fuzzer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        assert wait(conn, "HEARTBEAT") is not None
        frame = M.MAVLink(None, 200, 1).param_request_list_encode(0, 0).pack(M.MAVLink(None, 200, 1))
        assert len(frame) == 13
        copies = 65507 // len(frame)
        fuzzer.sendto(frame * copies, vehicle.link.address)
        values = [m.param_id for _, m in collect(conn, 1.5) if m.get_type() == "PARAM_VALUE"]
        record("flood", 1)
        stats = vehicle.link.stats
        assert stats["overload"] == copies - MAX_BACKLOG and stats["received"] == MAX_BACKLOG
        assert vehicle.link.dropped() == copies - MAX_BACKLOG
        assert set(values) == set(SPECS)
        polls = MAX_BACKLOG // MAX_MESSAGES_PER_POLL  # polls with requests in them, each restarting the list
        assert len(values) <= PARAMS_PER_POLL * (polls + 1) + len(SPECS), len(values)
        assert answers(conn)
    finally:
        fuzzer.close()
        vehicle.close()
        conn.close()


# ------------------------------------------------------------------------------------------------ mission upload
LAT, LON = DEFAULT_HOME.latitude_deg, DEFAULT_HOME.longitude_deg


@st.composite
def noisy_uploads(draw: st.DrawFn) -> tuple[list[MissionItem], dict[int, list[tuple[str, int]]]]:
    """A valid mission and, per request (numbered from 0 as they come), what to send before the right item:
    ("copy", j) item j again (a duplicate or one out of order), ("foreign", -) the right seq from another station,
    ("fence", -) the right seq with mission_type FENCE."""
    n = draw(st.integers(1, 5))
    items = [MissionItem(i, 3, 16, int(i == 0), 1, 0.0, 0.0, 0.0, 0.0,
                         LAT + draw(st.floats(-1e-3, 1e-3)), LON + draw(st.floats(-1e-3, 1e-3)),
                         draw(st.floats(1.0, 50.0, width=32))) for i in range(n)]
    noise = st.one_of(st.tuples(st.just("copy"), st.integers(0, n - 1)),
                      st.tuples(st.sampled_from(["foreign", "fence"]), st.just(0)))
    schedule = draw(st.dictionaries(st.integers(0, 2 * n), st.lists(noise, min_size=1, max_size=3), max_size=n))
    return items, schedule


def send_item(encoder: M.MAVLink, item: MissionItem, mission_type: int = 0, z: float | None = None) -> None:
    encoder.mission_item_int_send(1, 1, item.seq, item.frame, item.command, item.current, item.autocontinue,
                                  item.param1, item.param2, item.param3, item.param4, round(item.x * 1e7),
                                  round(item.y * 1e7), item.z if z is None else z, mission_type)


@fuzz_settings(30)
@given(upload=noisy_uploads())
def test_mission_upload_survives_duplicated_and_foreign_items(gcs, upload) -> None:
    vehicle, conn, _ = gcs
    items, schedule = upload
    stats = vehicle.link.stats
    unexpected_before = stats["mission_item_unexpected"]
    foreigner = M.MAVLink(conn, 77, 190)  # another station on the same socket
    conn.mav.mission_count_send(1, 1, len(items), 0)
    requests, sent_noise, foreign = 0, 0, 0
    while (msg := wait(conn, ["MISSION_REQUEST_INT", "MISSION_ACK"], 2.0)) is not None:
        if msg.get_type() == "MISSION_ACK":
            break
        for kind, j in schedule.get(requests, []):
            if kind == "copy":
                send_item(conn.mav, items[j])
            else:  # the right seq, but not from the uploader or not for the mission: must never be stored
                send_item(foreigner if kind == "foreign" else conn.mav, items[msg.seq], 1 if kind == "fence" else 0,
                          z=999.0)
                foreign += 1
            sent_noise += 1
        send_item(conn.mav, items[msg.seq])
        requests += 1
    record("mission", requests + sent_noise)
    assert msg is not None and msg.type == M.MAV_MISSION_ACCEPTED, msg
    stored = vehicle.commander.mission.items
    assert len(stored) == len(items) and all(same_item(s, i, 1e-7) for s, i in zip(stored, items)), stored
    # the foreign and fence items are never taken, each counted (copies may be taken: they are the right items)
    assert until(lambda: stats["mission_item_unexpected"] - unexpected_before >= foreign, 1.0)
    assert stats["errors"] == 0 and stats["handler_errors"] == 0


# ------------------------------------------------------------------------------------------------ firmware process
@pytest.fixture(scope="module")
def firmware() -> Iterator[tuple[FirmwareRig, Any, socket.socket]]:
    """The firmware process on a simulated XSF, a station writing to it and a fuzzing socket."""
    with FirmwareRig() as rig:
        rig.wait_ready()
        writer = station(f"udpout:127.0.0.1:{rig.gcs_port}")
        fuzzer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        yield rig, writer, fuzzer
        fuzzer.close()
        writer.close()


def sim_time_ms(conn: Any) -> int:
    """The firmware's simulated clock: ATTITUDE.time_boot_ms, on request."""
    assert command(conn, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_ATTITUDE, timeout=ANSWER_S) == 0
    msg = wait(conn, "ATTITUDE", ANSWER_S)
    assert msg is not None
    return msg.time_boot_ms


def saturated(before: int, increase: int) -> int:
    return min(before + increase, 65535)  # SYS_STATUS counts are uint16


@fuzz_settings(15)
@given(batch=batches(GCS_MESSAGES))
def test_firmware_process_counts_what_it_drops(firmware, batch: list[Case]) -> None:
    rig, writer, fuzzer = firmware
    before, t0 = sys_status(writer), sim_time_ms(writer)
    for c in batch:
        fuzzer.sendto(c.data, ("127.0.0.1", rig.gcs_port))
    record("firmware", len(batch))
    after = sys_status(writer)  # the answer to a request sent after the batch: it has been handled
    # still stepping with the simulator (this process's simulator thread shares the GIL with hypothesis: 2 s)
    assert until(lambda: sim_time_ms(writer) > t0, 2.0, period_s=0.05)
    expected = expected_counts(batch)
    framing, unknown = expected["bad_data"] + expected["truncated"], expected["unknown_id"]
    if expected["noise"]:
        assert after.errors_comm >= saturated(before.errors_comm, framing + unknown + expected["noise"])
    else:
        assert (after.errors_count1, after.errors_count2, after.errors_count4) == (
            saturated(before.errors_count1, framing), saturated(before.errors_count2, unknown),
            saturated(before.errors_count4, other_target(batch)))
        assert after.errors_comm == saturated(before.errors_comm, framing + unknown + other_target(batch))
    assert rig.process.poll() is None


# ------------------------------------------------------------------------------------------------ HIL endpoint
SITL_MESSAGES = message([cls for cls in ALL_TYPES if cls.msgname != "HIL_ACTUATOR_CONTROLS"])  # replies: ours
SITL_BUCKETS = {"bad frame (CRC or framing)": "bad_data", "malformed bytes": "bad_data",
                "unknown message id": "unknown_id", "truncated frame": "truncated"}
INTERVALS = message([M.MAVLink_command_long_message],  # SET_MESSAGE_INTERVAL(HIL_STATE_QUATERNION, anything)
                    {"command": st.just(M.MAV_CMD_SET_MESSAGE_INTERVAL),
                     "param1": st.one_of(st.just(115.0), st.floats(width=32)),
                     "target_system": st.sampled_from([0, 1, 7])})
VEHICLE = load_vehicle(default_vehicle_path())
CHANNELS = [(c, 0.0, 1.0) for c in VEHICLE.actuators.motor_channels] + \
           [(c, -1.0, 1.0) for c in VEHICLE.actuators.swivel_channels]


@dataclass
class Injection:
    """What the fuzzing autopilot sends with one reply: ``cases`` before it, ``controls`` in it (None: zeros,
    disarmed); before the next reply a valid SET_MESSAGE_INTERVAL(HIL_STATE_QUATERNION, ``interval_us``: 4000 or
    -1, off).
    ``commanded_at``: the index of the frame whose reply followed that command."""

    cases: Sequence[Case]
    controls: list[float] | None = None
    armed: bool = False
    interval_us: int = 4000
    done: threading.Event = field(default_factory=threading.Event)
    commanded_at: int = -1

    def answered(self, frames: Sequence[SensorFrame]) -> bool:
        """HIL_STATE_QUATERNION as asked for in the frames a little after the request (a lockstep time-out, e.g.
        while a 64 KB datagram is parsed, shifts the exchange by a frame or two and may make the autopilot's link
        skip a stale frame): in each one at 4000 us, in none when switched off (-1)."""
        states = [f.state is not None for f in frames[self.commanded_at + 5:self.commanded_at + 11]]
        return len(states) == 6 and all(states) if self.interval_us == 4000 else not any(states)


class FuzzingAutopilot(Px4LikeAutopilot):
    """The PX4-like autopilot (disarmed, zeros) that sends each queued injection around its replies."""

    def __init__(self, transport: str, port: int) -> None:
        # silence_s: frames come at least every lockstep time-out (0.5 s), even when the stream has to resync
        super().__init__(transport, port, policy=self._policy, silence_s=5.0)
        self.injections: queue.Queue[Injection] = queue.Queue()
        self._commanding: Injection | None = None

    def _policy(self, frame: SensorFrame) -> tuple[Sequence[float], bool]:
        if self._commanding is not None:
            injection, self._commanding = self._commanding, None
            request = self.link.mav.command_long_encode(0, 0, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 115,
                                                        injection.interval_us, 0, 0, 0, 0, 0)
            self.link.send_raw(request.pack(self.link.mav))
            injection.commanded_at = len(self.frames) - 1
            injection.done.set()
            return [0.0] * 16, False
        try:
            injection = self.injections.get_nowait()
        except queue.Empty:
            return [0.0] * 16, False
        for c in injection.cases:
            self.link.send_raw(c.data)
        self._commanding = injection
        if injection.controls is None:
            return [0.0] * 16, False
        return injection.controls, injection.armed


@pytest.fixture(scope="module", params=["udp", "tcp"])
def hil(request: pytest.FixtureRequest) -> Iterator[tuple[Served, FuzzingAutopilot]]:
    served, pilot = serve_autopilot(VEHICLE, request.param, lambda port: FuzzingAutopilot(request.param, port),
                                    autopilot_timeout_s=60.0)
    assert until(lambda: len(pilot.frames) > 20, 30.0)  # in lockstep
    yield served, pilot
    served.endpoint.stop()
    served.join(10.0)
    pilot.join(10.0)


def sitl_buckets(served: Served) -> Counter[str]:
    stats = served.endpoint.stats
    buckets = Counter(accepted=sum(stats.received.values()) - stats.received.get("HIL_ACTUATOR_CONTROLS", 0))
    for kind, bucket in SITL_BUCKETS.items():
        buckets[bucket] += stats.dropped.get(kind, 0)
    return buckets


def actuator_issues(controls: list[float] | None) -> tuple[int, int]:
    """(non-finite, out of range) as the endpoint counts them: once per message, over the mapped channels."""
    if controls is None:
        return 0, 0
    values = [(controls[c], low, high) for c, low, high in CHANNELS]
    return (int(any(not math.isfinite(v) for v, _, _ in values)),
            int(any(math.isfinite(v) and not low <= v <= high for v, low, high in values)))


def interval_drops(cases: Sequence[Case]) -> tuple[int, int]:
    """(commands for another system, invalid HIL_STATE_QUATERNION intervals) among the accepted frames."""
    commands = [m for c in cases for m in c.messages() if m.get_type() == "COMMAND_LONG"]
    foreign = [m for m in commands if m.target_system not in (0, 1)]
    invalid = [m for m in commands if m not in foreign and m.command == M.MAV_CMD_SET_MESSAGE_INTERVAL
               and m.param1 == 115 and not (math.isfinite(m.param2) and m.param2 > 0) and m.param2 not in (-1, 0)]
    return len(foreign), len(invalid)


ALTERNATE = itertools.count()  # examples alternate the interval they ask for (on, off): each answer is visible
ACTUATORS = st.one_of(st.none(), st.lists(st.floats(width=32), min_size=16, max_size=16))


@fuzz_settings(30)
@given(batch=batches(st.one_of(SITL_MESSAGES, INTERVALS)), controls=ACTUATORS, armed=st.booleans())
def test_hil_endpoint_accounts_for_every_frame(hil, batch: list[Case], controls: list[float] | None,
                                               armed: bool) -> None:
    served, pilot = hil
    stream = served.endpoint.config.transport == "tcp"
    dropped = served.endpoint.stats.dropped
    before = sitl_buckets(served)
    drops_before = [dropped.get(k, 0) for k in ("non-finite actuator value", "out-of-range actuator value",
                                                "command for another system", "invalid message interval")]
    commands_before = served.endpoint.stats.received.get("COMMAND_LONG", 0)
    sim_before = served.endpoint.sim.time_s
    injection = Injection(batch, controls, armed, interval_us=(4000, -1)[next(ALTERNATE) % 2])
    pilot.injections.put(injection)
    record(f"hil-{'tcp' if stream else 'udp'}", len(batch))
    # a lost frame on a stream costs a lockstep time-out (0.5 s) per step: a few seconds in the worst case
    assert injection.done.wait(30.0), "the autopilot got no frame: the endpoint stopped stepping"
    n = injection.commanded_at
    assert until(lambda: len(pilot.frames) >= n + 11, 30.0), "the endpoint stopped stepping"
    assert served.endpoint.sim.time_s >= sim_before + 3 * EXCHANGE_PERIOD_S

    def delta() -> Counter[str]:
        d = sitl_buckets(served) - before
        d["accepted"] -= served.endpoint.stats.received.get("COMMAND_LONG", 0) - commands_before - sum(
            1 for c in batch for m in c.messages() if m.get_type() == "COMMAND_LONG")  # the test's own requests
        return d

    assert until(lambda: accounted(delta(), batch, stream), 5.0), (delta(), expected_counts(batch),
                                                                   [c.what for c in batch])
    desynced = stream and (expected_counts(batch)["noise"] or expected_counts(batch)["truncated"])
    if not desynced:
        assert injection.answered(pilot.frames), "SET_MESSAGE_INTERVAL not applied"
        expected = [*actuator_issues(controls if armed else None), *interval_drops(batch)]  # disarmed: zeros sent
        got = [dropped.get(k, 0) - b for k, b in zip(("non-finite actuator value", "out-of-range actuator value",
                                                      "command for another system", "invalid message interval"),
                                                     drops_before)]
        assert got == expected
    else:  # the stream resynchronises: a valid request sent now is answered
        for attempt in range(5):
            again = Injection([], interval_us=(4000, -1)[attempt % 2])
            pilot.injections.put(again)
            assert again.done.wait(30.0)
            assert until(lambda request=again: len(pilot.frames) >= request.commanded_at + 11, 30.0)
            if again.answered(pilot.frames):
                break
        else:
            pytest.fail("the TCP stream did not resynchronise after five requests")
    assert served.thread.is_alive() and pilot.error is None
