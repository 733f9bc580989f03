"""The SITL endpoint against a PX4-like autopilot over real loopback TCP and UDP sockets.

The autopilot (tests/px4_autopilot.py, on firmware_bridge.hil_link) does on the wire what PX4's simulator_mavlink
does: connects as TCP client or binds for UDP, sends HEARTBEAT and SET_MESSAGE_INTERVAL(115, 5000 us), and answers
each id-0 HIL_SENSOR with one HIL_ACTUATOR_CONTROLS (zeros until armed).  Most protocol tests use the rigid model,
which is fast; the vibration test compares both.
"""

from __future__ import annotations

import math
import os
import time

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")

from xsf_sitl.dynamics.simulation import Simulation  # noqa: E402
from xsf_sitl.sitl.endpoint import EndReason  # noqa: E402
from xsf_sitl.vehicle import default_vehicle_path, load_vehicle  # noqa: E402
from xsf_sitl.wire.geodesy import DEFAULT_HOME, isa_pressure_pa  # noqa: E402
from xsf_sitl.wire.hil import EXCHANGE_PERIOD_S, FIELDS_BARO, FIELDS_MAG  # noqa: E402
from xsf_sitl.wire.mavlink import mavlink, parse_datagram  # noqa: E402

from .firmware_rig import Served, serve_autopilot  # noqa: E402  (Served: also used by test_fuzz)
from .helpers import until  # noqa: E402
from .px4_autopilot import Px4LikeAutopilot  # noqa: E402

EXCHANGE_US = round(EXCHANGE_PERIOD_S * 1e6)


@pytest.fixture(scope="module")
def xsf():
    return load_vehicle(default_vehicle_path())


def fly(served, transport="tcp", **kwargs):
    pilot = Px4LikeAutopilot(transport, served.port, **kwargs)
    pilot.start()
    return pilot


@pytest.mark.parametrize("transport", ["tcp", "udp"])
def test_lockstep_one_to_one(xsf, transport):
    # PX4's contract: one HIL_ACTUATOR_CONTROLS per id-0 HIL_SENSOR, time_usec > 0 and strictly increasing by
    # the exchange period (4000 us).  3000 exchanges in lockstep, both transports.
    # UDP has no disconnect: the endpoint ends when the autopilot falls silent
    served, pilot = serve_autopilot(xsf, transport, lambda port: Px4LikeAutopilot(transport, port, max_frames=3000),
                                    autopilot_timeout_s=0.0 if transport == "tcp" else 1.0)
    pilot.join(120)
    summary = served.join()
    assert pilot.error is None, pilot.error
    assert len(pilot.frames) == 3000, (len(pilot.frames), summary.text())
    times = np.array([f.time_usec for f in pilot.frames])
    assert times[0] > 0
    steps = np.diff(times)
    assert np.all(steps > 0), np.unique(steps)
    # once lockstep runs, exactly one period per exchange: no sensor message is skipped or repeated
    assert np.all(steps[10:] == EXCHANGE_US), (np.unique(steps), np.flatnonzero(steps[10:] != EXCHANGE_US)[:10] + 10,
                                               summary.text())
    assert summary.received["HIL_ACTUATOR_CONTROLS"] >= 2999, summary.received
    # each of the autopilot's answers is the lockstep answer to its frame or a late answer to a free-run frame
    # (how many frames free-run before the first answer depends on how fast the autopilot starts: up to 119 seen
    # under load, 0.5 s)
    stale = summary.dropped.get("stale actuator message", 0)
    assert summary.lockstep_exchanges + stale >= 2990, summary.text()
    assert summary.received.get("HEARTBEAT") == 1 and summary.received.get("COMMAND_LONG") == 1, summary.received
    # nothing dropped, except (UDP) the steps taken after the autopilot fell silent, before the time-out, and the
    # late answers to free-run frames that arrive once the lockstep has begun (applied, not taken as answers)
    assert set(summary.dropped) <= {"lockstep step without an actuator message", "stale actuator message"}, \
        summary.dropped
    assert summary.dropped.get("lockstep step without an actuator message", 0) <= 2
    # each stale answer belongs to a frame not answered in lockstep: a free-run one, or one the lockstep time-out
    # gave up on (on a loaded machine)
    unanswered = summary.exchanges - summary.lockstep_exchanges
    unanswered += summary.dropped.get("lockstep step without an actuator message", 0)
    assert summary.dropped.get("stale actuator message", 0) <= unanswered, summary.dropped
    # HIL_STATE_QUATERNION at the 5000 us PX4 asked for: 200 of 250 exchanges
    with_state = sum(1 for f in pilot.frames[100:] if f.state is not None)
    assert with_state == pytest.approx(0.8 * (len(pilot.frames) - 100), rel=0.02)


def test_sensor_rates_and_units_at_rest(xsf):
    # At rest on the ground, with noise (as PX4 needs): accelerometer about -g on z (specific force, FRD);
    # barometer the ISA pressure at the home altitude; magnetometer the World Magnetic Model's field at home
    # (body = NED at zero yaw); GPS at the home point.  Rates: mag 100 Hz, baro 50 Hz, GPS at the vehicle's rate.
    served = Served(xsf, transport="tcp")
    pilot = fly(served, max_frames=1250)  # 5 s
    pilot.join(60)
    served.join()
    frames = pilot.frames[250:]  # after the feet have settled
    n = len(frames)
    mags = [f.sensor for f in frames if f.sensor.fields_updated & FIELDS_MAG == FIELDS_MAG]
    baros = [f.sensor for f in frames if f.sensor.fields_updated & FIELDS_BARO == FIELDS_BARO]
    gps = [f.gps for f in frames if f.gps is not None]
    assert len(mags) == pytest.approx(0.4 * n, abs=2)
    assert len(baros) == pytest.approx(0.2 * n, abs=2)
    assert len(gps) == pytest.approx(n * EXCHANGE_PERIOD_S * xsf.sensors.gps_rate_hz, abs=2)
    acc = np.array([[f.sensor.xacc, f.sensor.yacc, f.sensor.zacc] for f in frames]).mean(axis=0)
    # tolerance 0.05 m/s^2: turn-on bias of a MEMS accelerometer (vehicle file) plus the mean of the noise
    np.testing.assert_allclose(acc, [0.0, 0.0, -9.80665], atol=0.05 + xsf.sensors.accel_turn_on_bias_m_s2 * 3)
    home = DEFAULT_HOME
    pressure_hpa = np.mean([b.abs_pressure for b in baros])
    altitude = home.altitude_m + 0.149  # O_c height above the ground at rest
    # tolerance 0.05 hPa (0.4 m): baro noise averaged over 200 samples and the feet's compression
    assert pressure_hpa == pytest.approx(isa_pressure_pa(altitude) / 100.0, abs=0.05)
    field = np.array([[m.xmag, m.ymag, m.zmag] for m in mags]).mean(axis=0)
    expected = served.sensors.earth_field_ned_tesla * 1e4  # gauss
    np.testing.assert_allclose(field, expected, atol=0.005)  # mag noise averaged over 400 samples
    lat = np.mean([g.lat for g in gps]) * 1e-7
    lon = np.mean([g.lon for g in gps]) * 1e-7
    # tolerance 2e-5 deg (about 2 m): GPS noise of a few tens of cm, random walk included
    assert lat == pytest.approx(home.latitude_deg, abs=2e-5)
    assert lon == pytest.approx(home.longitude_deg, abs=2e-5)
    assert all(g.fix_type == 3 and g.satellites_visible >= 6 and g.eph < 300 and g.epv < 500 for g in gps)


def test_hover_command_keeps_vehicle_airborne(xsf):
    # The autopilot arms, climbs at 1.15 x hover speed for 1.5 s, then holds the hover command: the vehicle stays
    # off the ground and its climb dies away with the rotors' heave damping (ground truth from HIL_STATE_QUATERNION
    # over the last 1.5 s: the vertical acceleration opposes the climb, a = Z_w v with Z_w about -0.44 1/s, the
    # aerodynamics issue's blade-element estimate for this rotor; bounds -0.7..-0.2 1/s for the inflow's lag and the
    # mean over a window in which v changes).
    hover = xsf.rotor.hover_speed_rad_s / xsf.rotor.max_speed_rad_s

    def policy(frame):
        u = 1.15 * hover if frame.time_usec < 1_500_000 else hover
        return [u, u, u, u], True

    served = Served(xsf, transport="tcp")
    pilot = fly(served, policy=policy, max_frames=1000)  # 4 s
    pilot.join(60)
    served.join()
    states = [f.state for f in pilot.frames if f.state is not None]
    altitude = states[-1].alt * 1e-3 - DEFAULT_HOME.altitude_m
    assert altitude > 0.5, altitude
    late = [s for s in states if s.time_usec >= 2_500_000]
    accel = (late[-1].vz - late[0].vz) * 1e-2 / ((late[-1].time_usec - late[0].time_usec) * 1e-6)
    climb = sum(s.vz for s in late) * 1e-2 / len(late)  # NED: negative while climbing
    assert climb < -0.1, climb
    assert -0.7 < accel / climb < -0.2, (accel, climb)


def _hover_spectrum(xsf, model):
    hover_speed = xsf.rotor.hover_speed_rad_s
    sim = Simulation(xsf, model, on_ground=False)
    sim.set_state(position_ned_m=[0.0, 0.0, -20.0], rotor_speed_rad_s=[hover_speed] * 4)
    u = hover_speed / xsf.rotor.max_speed_rad_s
    served = Served(xsf, model, sim=sim, noise=False)
    pilot = fly(served, policy=lambda f: ([u] * 4, True), max_frames=1000)  # 4 s
    pilot.join(120)
    served.join()
    acc = np.array([[f.sensor.xacc, f.sensor.yacc, f.sensor.zacc] for f in pilot.frames[125:]])
    acc -= acc.mean(axis=0)
    window = np.hanning(len(acc))[:, None]
    power = (np.abs(np.fft.rfft(acc * window, axis=0)) ** 2).sum(axis=1)
    freqs = np.fft.rfftfreq(len(acc), EXCHANGE_PERIOD_S)
    return freqs, power


def test_vibration_from_flexible_bodies_in_accelerometer(xsf):
    # The accelerometer sees the vibration the flexible arms and blades feed into the central body: energy near
    # the arm's first bending frequency (9.4 Hz clamped; the vehicle's umbrella mode is somewhat higher) and at
    # twice the rotor frequency (2 x 96.7 Hz = 193 Hz, which the 250 Hz sensor stream aliases to 56.7 Hz, as a
    # real 250 Hz IMU stream would).  With the rigid model neither is there: ratio > 100 in each band.
    f_flex, p_flex = _hover_spectrum(xsf, "flexible")
    _, p_rigid = _hover_spectrum(xsf, "rigid")
    two_per_rev = 2.0 * xsf.rotor.hover_speed_rad_s / (2 * math.pi)
    alias = abs(two_per_rev - 1.0 / EXCHANGE_PERIOD_S)
    for low, high in [(8.0, 14.0), (alias - 2.0, alias + 2.0)]:
        band = (f_flex >= low) & (f_flex <= high)
        assert p_flex[band].max() > 100.0 * max(p_rigid[band].max(), 1e-12), (low, high)


def test_bad_input_is_dropped_and_counted(xsf):
    # Garbage bytes, a frame with a corrupted CRC, an unknown message id, and actuator messages with NaN, inf and
    # out-of-range controls: the endpoint keeps stepping, keeps answering, and counts each kind.
    rng = np.random.default_rng(3)

    def policy(frame):
        k = len(pilot.frames)
        if k == 50:
            pilot.link.send_raw(bytes(rng.integers(0, 256, 500, dtype=np.uint8)))
        if k == 60:
            good = pilot.link.mav.heartbeat_encode(2, 12, 0, 0, 0).pack(pilot.link.mav)
            bad = bytearray(good)
            bad[-1] ^= 0xFF
            pilot.link.send_raw(bytes(bad))
        if k == 70:
            unknown = bytearray(pilot.link.mav.heartbeat_encode(2, 12, 0, 0, 0).pack(pilot.link.mav))
            unknown[7], unknown[8], unknown[9] = 0xF0, 0xFE, 0x00
            pilot.link.send_raw(bytes(unknown))
        if 80 <= k < 90:
            return [float("nan"), float("inf"), 2.0, -1.0, 5.0, float("-inf")], True
        return [0.1] * 4, True

    served = Served(xsf, transport="tcp")
    pilot = Px4LikeAutopilot("tcp", served.port, policy=policy, max_frames=400)
    pilot.start()
    pilot.join(60)
    summary = served.join()
    assert pilot.error is None
    assert len(pilot.frames) == 400  # still answering after all of it
    assert summary.lockstep_exchanges >= 390
    dropped = summary.dropped
    assert dropped.get("bad frame (CRC or framing)", 0) >= 1
    assert dropped.get("unknown message id", 0) >= 1
    assert dropped.get("non-finite actuator value", 0) == 10
    assert dropped.get("out-of-range actuator value", 0) == 10
    once = [line for line in served.logs if "non-finite" in line]
    assert len(once) == 1  # reported once per kind


def test_stale_actuator_message_does_not_shift_the_lockstep(xsf):
    """At frame 100 the autopilot sends a late duplicate of its answer to frame 99 before the answer to frame 100.
    The endpoint applies it but keeps waiting: every step still runs on the answer to its own HIL_SENSOR (the
    motor command encodes the frame's index), and the stale message is counted."""

    def command(k: int) -> float:
        return 0.05 + 0.001 * (k % 200)

    def policy(frame):
        k = len(pilot.frames) - 1
        if k == 100:  # on its own, before the answer (in one TCP read they would be parsed together): the answer
            # goes once the endpoint has counted the stale message
            stale = served.endpoint.stats.dropped.get("stale actuator message", 0)
            pilot.link.send_actuators(pilot.frames[99].time_usec, [command(99)] * 4, True)
            assert until(lambda: served.endpoint.stats.dropped.get("stale actuator message", 0) > stale, 10.0, 0.001)
        return [command(k)] * 4, True

    applied: list[tuple[int, float]] = []  # (time_usec of the step, motor command the endpoint holds for it)
    served = Served(xsf, transport="tcp",
                    observers=[lambda s: applied.append((int(round(s.time_s * 1e6)), served.endpoint.motors[0]))])
    pilot = Px4LikeAutopilot("tcp", served.port, policy=policy, max_frames=300)
    pilot.start()
    pilot.join(60)
    summary = served.join()
    assert pilot.error is None
    index = {f.time_usec: k for k, f in enumerate(pilot.frames)}
    checked = [(index[t], m) for t, m in applied if t in index and 20 <= index[t] < 299]
    assert len(checked) > 250
    wrong = [(k, m) for k, m in checked if m != pytest.approx(command(k), abs=1e-6)]
    assert wrong == [], wrong[:5]
    # the injected one, and (on a loaded machine) late answers to the free-run frames before the lockstep began
    assert summary.dropped.get("stale actuator message", 0) >= 1, summary.dropped


@pytest.mark.parametrize("lockstep_timeout_s, waits", [(None, True), (0.2, False)])
def test_a_slow_answer_is_waited_for_without_a_lockstep_time_out(xsf, lockstep_timeout_s, waits):
    """The autopilot takes 0.6 s to answer frame 100 (a descheduled process on a loaded machine).  Without a
    lockstep time-out (the built-in firmware's rig) every step still runs on the answer to its own frame, so the
    flight cannot depend on the machine's load; the control, a 0.2 s time-out, runs that step on the previous
    command and counts it."""

    def command(k: int) -> float:
        return 0.05 + 0.001 * (k % 200)

    def policy(frame):
        k = len(pilot.frames) - 1
        if k == 100:
            time.sleep(0.6)
        return [command(k)] * 4, True

    applied: list[tuple[int, float]] = []
    served = Served(xsf, transport="tcp", lockstep_timeout_s=lockstep_timeout_s,
                    observers=[lambda s: applied.append((int(round(s.time_s * 1e6)), served.endpoint.motors[0]))])
    pilot = Px4LikeAutopilot("tcp", served.port, policy=policy, max_frames=200)
    pilot.start()
    pilot.join(60)
    summary = served.join()
    index = {f.time_usec: k for k, f in enumerate(pilot.frames)}
    wrong = [k for t, m in applied if (k := index.get(t)) is not None and 20 <= k < 199
             and m != pytest.approx(command(k), abs=1e-6)]
    timeouts = summary.dropped.get("lockstep step without an actuator message", 0)
    if waits:
        assert wrong == [] and timeouts == 0, (wrong[:5], summary.dropped)
    else:
        assert 100 in wrong and timeouts >= 1, (wrong[:5], summary.dropped)


def test_silent_autopilot_is_reported_then_times_out(xsf):
    # An autopilot that stops answering in lockstep: a periodic "waiting for autopilot" line, not a silent hang;
    # with an autopilot time-out the run ends with a clear reason.
    served = Served(xsf, transport="tcp", autopilot_timeout_s=2.5)
    pilot = fly(served, max_frames=10_000, reply=lambda i: i < 100, silence_s=10.0)
    summary = served.join(30)
    assert summary.end is EndReason.AUTOPILOT_SILENT and "silent" in summary.reason
    assert any("waiting for autopilot" in line for line in served.logs)
    pilot.link.close()


def test_disconnect_ends_cleanly_or_reconnects(xsf):
    # PX4 does not reconnect when the link goes; a restarted PX4 connects again.  Without --reconnect the run ends
    # with a summary; with it a second autopilot picks up where the first left, time still increasing.
    served = Served(xsf, transport="tcp")
    first = fly(served, max_frames=100)
    first.join(30)
    summary = served.join(30)
    assert summary.end is EndReason.AUTOPILOT_LEFT and "closed" in summary.reason and summary.connections == 1

    served = Served(xsf, transport="tcp", reconnect=True, autopilot_timeout_s=20.0)
    first = fly(served, max_frames=100)
    first.join(30)
    second = fly(served, max_frames=100)
    second.join(30)
    served.endpoint.stop()
    summary = served.join(30)
    assert summary.connections == 2
    # the second picks up at the frame the first left (its last answer is lost when the first closes with frames
    # unread: TCP then resets the connection, and the reset discards what the simulator had not read) or at the
    # frame after it, and time runs on from there
    assert second.frames[0].time_usec - first.frames[-1].time_usec in (0, EXCHANGE_US)
    assert np.all(np.diff([f.time_usec for f in second.frames]) > 0)


def test_binds_to_loopback_by_default(xsf):
    served = Served(xsf, transport="tcp")
    assert served.endpoint.transport.listener.getsockname()[0] == "127.0.0.1"
    served.endpoint.stop()
    served.join(10)



def test_a_datagram_parses_as_pymavlink_parses_it():
    # parse_datagram decodes the usual datagram (one whole unsigned MAVLink 2 frame) without the byte-stream parser:
    # the same messages, fields, header and bytes as parse_buffer gives, for that datagram and for every other
    # kind (two frames, a bad CRC, a truncated frame, MAVLink 1, garbage), which go through parse_buffer
    sender = mavlink.MAVLink(None, 1, 200)
    state = sender.hil_state_quaternion_encode(123456, [0.5, 0.5, -0.5, 0.5], 0.1, -0.2, 0.3, 486172220, 24086110,
                                               85000, 1, -2, 3, 4, 5, 6, -7, 8).pack(sender)
    sensor = sender.hil_sensor_encode(4000, 0.1, 0.2, -9.8, 0.01, 0.02, 0.03, 0.2, 0.0, 0.4, 1001.0, 0.0, 85.0,
                                      15.0, 0x1FFF, 0).pack(sender)
    bad_crc = bytearray(state)
    bad_crc[-1] ^= 0xFF
    heartbeat_v1 = sender.heartbeat_encode(2, 12, 0, 0, 0).pack(sender, force_mavlink1=True)
    for data in (state, sensor, state + sensor, bytes(bad_crc), state[:-3], heartbeat_v1, b"\x00\x01garbage"):
        fast, reference = mavlink.MAVLink(None, 1, 1), mavlink.MAVLink(None, 1, 1)
        fast.robust_parsing = reference.robust_parsing = True
        got, expected = parse_datagram(fast, data), reference.parse_buffer(data) or []
        assert [m.get_type() for m in got] == [m.get_type() for m in expected], data
        for a, b in zip(got, expected):
            assert a.to_dict() == b.to_dict() and bytes(a.get_msgbuf()) == bytes(b.get_msgbuf())
            if a.get_type() != "BAD_DATA":
                assert (a.get_srcSystem(), a.get_srcComponent(), a.get_seq()) == (1, 200, 0)
        assert fast.buf_len() == reference.buf_len()
    assert parse_datagram(mavlink.MAVLink(None), state)[0].get_type() == "HIL_STATE_QUATERNION"
