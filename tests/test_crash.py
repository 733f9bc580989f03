"""A crash is part of a flight (issue #13): past the linear-beam range the simulation goes on and counts it; the
airframe's contact points (arm tips, rotor disc rims, body top) hold a vehicle that flips, loses a motor or drops;
the SITL keeps answering its autopilot after the impact.

The references: the static rest heights of a body on its contact springs (m g / (n k) below the contact points'
height), gravity's free-fall time, and for the range counts the tip deflections of the returned states.
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from xsf_sitl.commands.outcome import Outcome, exit_code
from xsf_sitl.dynamics.simulation import (
    LINEAR_BEAM_LIMIT,
    LinearRangeWarning,
    Simulation,
    SimulationError,
    State,
)
from xsf_sitl.sitl.endpoint import EndReason
from xsf_sitl.vehicle import GRAVITY_M_S2, default_vehicle_path, load_vehicle
from xsf_sitl.wire.hil import EXCHANGE_PERIOD_S

from .firmware_rig import ANSWER_S, FirmwareRig, mavlink, serve_autopilot, station
from .helpers import command, until
from .px4_autopilot import Px4LikeAutopilot

VEHICLE = load_vehicle(default_vehicle_path())
DT = EXCHANGE_PERIOD_S
FLIP = [1.0, 0.7, 0.0, 0.7]  # rotor 1 (arm +y) full, rotor 3 (arm -y) off: rolls the vehicle over in about 0.3 s
FLIP_S = 0.35  # then every motor off: it lands on its back


def contact_points(vehicle=VEHICLE) -> np.ndarray:
    return np.array([*vehicle.landing_gear.feet_m, *vehicle.contact_points_m])


def lowest_depth(state: State, vehicle=VEHICLE) -> float:
    """Penetration of the lowest contact point into the ground (positive: below z_NED = 0)."""
    return float(np.max(state.position_ned_m[2] + contact_points(vehicle) @ state.rotation_body_to_ned[2]))


def assert_finite(state: State) -> None:
    for name in ("position_ned_m", "velocity_ned_m_s", "attitude_wxyz", "angular_velocity_frd_rad_s",
                 "modal_coords", "modal_rates", "arm_tip_deflection_m", "blade_tip_deflection_m"):
        assert np.all(np.isfinite(getattr(state, name))), name


def tip_ratio(state: State) -> float:
    """The largest tip deflection / length of the arms and blades."""
    return max(np.abs(state.arm_tip_deflection_m).max() / VEHICLE.arm.length_m,
               np.abs(state.blade_tip_deflection_m).max() / VEHICLE.blade.length_m)


def run(sim: Simulation, seconds: float, motors) -> list[State]:
    """``motors``: 4 commands, or a function of time giving them."""
    states = []
    for i in range(round(seconds / DT)):
        states.append(sim.step(motors(sim.time_s) if callable(motors) else motors, [0.0, 0.0], DT))
    return states


def squeeze(points_down: int) -> float:
    """Static compression of ``points_down`` equal contact springs under the whole weight."""
    return VEHICLE.total_mass_kg * GRAVITY_M_S2 / (points_down * VEHICLE.landing_gear.stiffness_n_m)


def test_default_contact_points_follow_the_geometry_and_a_file_can_list_its_own(tmp_path: Path) -> None:
    # References: the paper's geometry (arm tips at root radius + arm length = 0.31 m; disc rims 0.11 m around
    # them, 3 cm up; the body top 5 cm up at 8 cm radius)
    points = np.array(VEHICLE.contact_points_m)
    assert points.shape == (4 * (1 + 6) + 4, 3)
    radii = np.hypot(points[:, 0], points[:, 1])
    tips = points[np.isclose(points[:, 2], 0.0)]
    np.testing.assert_allclose(np.hypot(tips[:, 0], tips[:, 1]), 0.31, atol=1e-12)
    assert radii.max() == pytest.approx(0.31 + 0.11, abs=1e-12)
    top = points[np.isclose(points[:, 2], -0.05)]
    np.testing.assert_allclose(np.hypot(top[:, 0], top[:, 1]), 0.08, atol=1e-12)
    assert len(top) == 4
    # a file listing its own points (an empty list: none), through a base file
    derived = tmp_path / "mine.toml"
    derived.write_text(f'base = "{default_vehicle_path()}"\nname = "mine"\n[landing_gear]\n'
                       'contact_points_m = [[0.0, 0.0, -0.2]]\n')
    assert load_vehicle(derived).contact_points_m == ((0.0, 0.0, -0.2),)
    derived.write_text(f'base = "{default_vehicle_path()}"\nname = "mine"\n[landing_gear]\ncontact_points_m = []\n')
    assert load_vehicle(derived).contact_points_m == ()
    derived.write_text(f'base = "{default_vehicle_path()}"\nname = "mine"\n[landing_gear]\n'
                       'contact_points_m = [[0.0, 0.0]]\n')
    with pytest.raises(ValueError, match=r"landing_gear.contact_points_m\[0\] must be a list of 3"):
        load_vehicle(derived)


def test_a_flip_ends_resting_upside_down_on_the_body_top() -> None:
    # Rigid model (its 1 ms step with the contact's iteration-matrix terms): after 3 s the vehicle lies on its back.
    # Reference: on the four body-top points the centre sits h/2 - m g/(4k) above the ground (49.1 mm); tolerance
    # 0.5 mm (the points touch unevenly if it is not level: 1 deg of tilt moves the lowest one 1.4 mm).  At rest:
    # speeds below 1 mm/s and 0.01 rad/s (measured 1e-15).  Control: without the airframe's contact points the same
    # flip falls through the ground (its centre ends 0.15 m below it, the feet above it on their springs).
    sim = Simulation(VEHICLE, "rigid")
    states = run(sim, 3.0, lambda t: FLIP if t < FLIP_S else [0.0] * 4)
    end = states[-1]
    assert_finite(end)
    assert end.rotation_body_to_ned[2, 2] < -0.999  # body z up within 2.6 deg
    assert -end.position_ned_m[2] == pytest.approx(0.5 * VEHICLE.central_body.height_m - squeeze(4), abs=5e-4)
    assert np.linalg.norm(end.velocity_ned_m_s) < 1e-3 and np.linalg.norm(end.angular_velocity_frd_rad_s) < 1e-2
    assert 0.0 < lowest_depth(end) < 2e-3
    bare = Simulation(VEHICLE.with_changes(landing_gear={"contact_points_m": ()}), "rigid")
    assert run(bare, 3.0, lambda t: FLIP if t < FLIP_S else [0.0] * 4)[-1].position_ned_m[2] > 0.1


def test_a_flip_of_the_flexible_model_goes_on_beyond_the_linear_range_and_comes_to_rest() -> None:
    # The same flip on the flexible model: the impacts bend the blades far beyond the linear-beam range (counted,
    # not an error) and the vehicle bounces until it rests on some contact points.  Tolerances: resting = the lowest
    # contact point within 0 and 4 mm of penetration (static squeeze 0.9-3.6 mm on 4..1 points), speed below 5 cm/s
    # (blade and arm vibration, 1-2 % damped, still rings after 3 s).
    sim = Simulation(VEHICLE, "flexible")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        states = run(sim, 3.0, lambda t: FLIP if t < FLIP_S else [0.0] * 4)
    end = states[-1]
    assert_finite(end)
    assert 0.0 < lowest_depth(end) < 4e-3 and np.linalg.norm(end.velocity_ned_m_s) < 0.05
    report = sim.linear_range
    assert report.exceeded and report.time_outside_s > 0.0
    assert [w.category for w in caught] == [LinearRangeWarning]


def test_a_motor_cut_at_3_m_ends_on_the_ground_at_rest() -> None:
    # Hovering at 3 m, rotor 1 stops (command 0) and the three others hold the hover command throughout (no crash
    # detection): the vehicle rolls over as it falls and lies on its back, the three rotors pressing it into the
    # ground.  Reference: free fall from 3 m takes 0.76 s to the feet, the remaining thrust slows it: first touch
    # within 0.72-1.2 s.  At rest after 4 s: the lowest contact point squeezed 0-5 mm (weight plus three rotors'
    # thrust on one to four points: 3.4 mm measured), speed below 1 cm/s (rigid) or 5 cm/s (flexible: the blades
    # and arms still ring), finite.
    hover = VEHICLE.rotor.hover_speed_rad_s / VEHICLE.rotor.max_speed_rad_s
    for model in ("rigid", "flexible"):
        sim = Simulation(VEHICLE, model)
        sim.set_state(position_ned_m=[0.0, 0.0, -3.0], rotor_speed_rad_s=[VEHICLE.rotor.hover_speed_rad_s] * 4)
        touched, states = None, []
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", LinearRangeWarning)
            for _ in range(round(4.0 / DT)):
                states.append(sim.step([0.0, hover, hover, hover], [0.0, 0.0], DT))
                if touched is None and lowest_depth(states[-1]) > 0.0:
                    touched = states[-1].time_s
        assert touched is not None and math.sqrt(2 * 2.85 / GRAVITY_M_S2) * 0.95 < touched < 1.2, (model, touched)
        end = states[-1]
        assert_finite(end)
        assert 0.0 < lowest_depth(end) < 5e-3, model
        assert np.linalg.norm(end.velocity_ned_m_s) < (1e-2 if model == "rigid" else 5e-2), model
        assert abs(abs(math.degrees(end.euler_rad[0])) - 180.0) < 10.0, (model, end.euler_rad)  # on its back


def test_a_drop_from_5_m_rests_on_its_feet_and_counts_the_time_outside_the_linear_range() -> None:
    # Rotors off, released at z = -5 m.  References: it touches at t = sqrt(2 (5 - 0.15) / g) = 0.994 s; at rest
    # the centre sits at the feet's rest height (0.149 m above ground, the sag of the arms adds nothing: the feet
    # are on the rigid body), within 2 mm; speed below 2 cm/s after 3 s (the blades still ring).  The impact
    # (about 100 g on the feet) bends the paper's soft arms and blades beyond 0.25 of their length: the time
    # counted is that of the states outside (4 ms per exchange), the first one at the impact, warned once.
    sim = Simulation(VEHICLE, "flexible")
    rest = sim.state.position_ned_m[2]
    sim.set_state(position_ned_m=[0.0, 0.0, -5.0])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        states = run(sim, 3.0, [0.0] * 4)
    end = states[-1]
    assert_finite(end)
    assert end.position_ned_m[2] == pytest.approx(rest, abs=2e-3)
    assert np.linalg.norm(end.velocity_ned_m_s) < 0.02
    ratios = [tip_ratio(s) for s in states]
    outside = [s for s, r in zip(states, ratios) if r > LINEAR_BEAM_LIMIT]
    report = sim.linear_range
    assert outside and report.time_outside_s == pytest.approx(len(outside) * DT, abs=1e-9)
    assert report.first_exceeded_s == pytest.approx(outside[0].time_s, abs=1e-9)
    assert report.first_exceeded_s == pytest.approx(math.sqrt(2 * 4.85 / GRAVITY_M_S2), abs=0.03)
    assert report.worst_ratio == pytest.approx(max(ratios), rel=1e-12)
    assert re.fullmatch(r"(arm|blade)[1-4][ab]?", report.worst_body)
    assert [w.category for w in caught] == [LinearRangeWarning]
    assert "outside the linear-beam range for" in report.text()


def forced(stop: bool = False) -> Simulation:
    """On the ground with arm 1 bent down by 0.3 of its length (beyond the 0.25 range), released."""
    sim = Simulation(VEHICLE, "flexible", stop_outside_linear_range=stop)
    q = sim.state.modal_coords.copy()
    vertical = sim.layout.arm(0) - 6 + sim.layout.arm_modes  # arm 1's first vertical mode
    sagging = sim.state.arm_tip_deflection_m[0, 1]
    unit = q.copy()
    unit[vertical] += 1e-3
    sim.set_state(modal_coords=unit)
    per_q = (sim.state.arm_tip_deflection_m[0, 1] - sagging) / 1e-3
    q[vertical] += 0.3 * VEHICLE.arm.length_m / per_q
    sim.set_state(modal_coords=q)
    assert abs(sim.state.arm_tip_deflection_m[0, 1]) > LINEAR_BEAM_LIMIT * VEHICLE.arm.length_m
    return sim


def test_a_forced_deflection_is_counted_and_warned_once_or_stops_when_asked() -> None:
    # Reference: the returned states' own tip deflections; each call of 4 ms ending outside counts 4 ms.
    sim = forced()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        states = run(sim, 0.1, [0.0] * 4)
    outside = [s for s in states if tip_ratio(s) > LINEAR_BEAM_LIMIT]
    assert len(outside) >= 1
    report = sim.linear_range
    assert report.time_outside_s == pytest.approx(len(outside) * DT, abs=1e-9)
    assert report.first_exceeded_s == pytest.approx(DT, abs=1e-9) and report.worst_body == "arm1"
    assert report.worst_ratio > LINEAR_BEAM_LIMIT
    (warning,) = caught
    assert warning.category is LinearRangeWarning and "arm1 tip deflection" in str(warning.message)
    # with stop_outside_linear_range the first such step is an error and the state before it is kept
    sim = forced(stop=True)
    before = sim.state
    with pytest.raises(SimulationError, match=r"arm1 tip deflection [\d.]+ m exceeds the linear-beam range"):
        sim.step([0.0] * 4, [0.0, 0.0], DT)
    assert sim.time_s == before.time_s
    np.testing.assert_array_equal(sim.state.modal_coords, before.modal_coords)
    # a normal run reports nothing outside
    quiet = Simulation(VEHICLE, "flexible")
    run(quiet, 0.2, [0.6] * 4)
    assert not quiet.linear_range.exceeded and quiet.linear_range.text() == "within the linear-beam range"
    assert 0.0 < quiet.linear_range.worst_ratio < LINEAR_BEAM_LIMIT


SOFT_ARMS = 1.5e8  # 8 x softer than the paper's arm: full throttle bends it past 0.25 L in about 36 ms


@pytest.mark.slow  # two processes (about 10-20 s on the shared machine): the flight tier
def test_simulate_goes_on_and_counts_or_stops_with_the_flag(tmp_path: Path) -> None:
    # End to end through the CLI: simulate 0.3 s at full throttle with soft arms; references as above.
    vehicle = tmp_path / "soft.toml"
    vehicle.write_text(f'base = "{default_vehicle_path()}"\nname = "soft"\n[arm]\nyoungs_modulus_pa = {SOFT_ARMS:g}\n')
    command = [sys.executable, "-m", "xsf_sitl", "simulate", "--vehicle", str(vehicle), "--throttle", "1",
               "--duration", "0.3"]
    proc = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == exit_code(Outcome.DONE), proc.stderr
    warned = [line for line in proc.stderr.splitlines() if "linear-beam range" in line]
    assert len(warned) == 1 and warned[0].startswith("xsf-sitl: warning: arm"), proc.stderr
    found = re.search(r"outside the linear-beam range for ([\d.]+) s from t = ([\d.]+) s; worst (\w+) at ([\d.]+) "
                      r"of its length", proc.stdout)
    assert found is not None, proc.stdout
    outside_s, first_s, ratio = float(found.group(1)), float(found.group(2)), float(found.group(4))
    assert 0.0 < first_s < 0.1 and 0.0 < outside_s <= 0.3 - first_s + DT and ratio > LINEAR_BEAM_LIMIT
    proc = subprocess.run([*command, "--stop-outside-linear-range"], cwd=tmp_path, capture_output=True, text=True,
                          timeout=300, check=False)
    assert proc.returncode == exit_code(Outcome.SIMULATION_STOPPED), proc.stderr
    assert re.fullmatch(r"xsf-sitl: error: arm\d tip deflection [\d.]+ m exceeds the linear-beam range \([\d.]+ m\) "
                        r"at t = [\d.]+ s; last good state kept \(t = [\d.]+ s\)", proc.stderr.strip()), proc.stderr


@pytest.mark.slow  # real sockets and threads: the flight tier
def test_the_sitl_keeps_answering_after_a_flip_onto_the_back() -> None:
    # Real HIL link (TCP loopback) and endpoint, a PX4-like autopilot that flips the vehicle then cuts the motors
    # (still armed, as an autopilot that has not detected the crash) and answers 1000 frames (4 s).  Every frame is
    # answered and finite; at the end the vehicle rests on its back and the accelerometer (no noise) reads the
    # ground's push along +z body, g within 0.1 m/s^2 (the contact's last millimetre of settling).
    def policy(frame):
        t = frame.time_usec * 1e-6
        return ([*(FLIP if t < FLIP_S else [0.0] * 4), 0.0, 0.0] + [0.0] * 10), True

    served, pilot = serve_autopilot(VEHICLE, "tcp", lambda port: Px4LikeAutopilot("tcp", port, policy=policy,
                                                                                    max_frames=1000),
                                    noise=False)
    pilot.join(60.0)
    summary = served.join(30.0)
    assert pilot.error is None and len(pilot.frames) == 1000
    assert summary.end is EndReason.AUTOPILOT_LEFT and summary.exchanges >= 1000
    for frame in pilot.frames:
        s = frame.sensor
        values = [s.xacc, s.yacc, s.zacc, s.xgyro, s.ygyro, s.zgyro, s.abs_pressure, s.pressure_alt]
        assert all(math.isfinite(v) for v in values), values
    last = pilot.frames[-1].sensor
    assert last.zacc == pytest.approx(GRAVITY_M_S2, abs=0.1) and abs(last.xacc) < 0.1 and abs(last.yacc) < 0.1
    end = served.rig.sim.state
    assert end.rotation_body_to_ned[2, 2] < -0.999 and 0.0 < lowest_depth(end) < 2e-3


@pytest.mark.slow  # the firmware's own process: the flight tier
def test_the_builtin_firmware_flips_a_miswired_vehicle_and_the_sitl_keeps_answering(tmp_path: Path) -> None:
    # The built-in firmware (its own process, real MAVLink on loopback) takes off a vehicle whose rotors 1 and 3
    # are wired to each other's outputs, a bad-wiring crash: its roll control pushes the wrong way and the vehicle
    # turns over at once.  Rigid model, real time.  After the crash the lockstep goes on: over 3 s of wall time at
    # least 2 s of simulated exchanges (the 2-core machine may lag), the firmware still sends heartbeats, and the
    # vehicle is on the ground upside down (body z up within 25 deg: the firmware still drives the motors),
    # touching it (lowest contact point 0-10 mm in: several points, thrust pressing), finite.
    miswired = tmp_path / "miswired.toml"
    miswired.write_text(f'base = "{default_vehicle_path()}"\nname = "miswired"\n[actuators]\n'
                        'motor_channels = [2, 1, 0, 3]\n')
    with FirmwareRig(vehicle_path=miswired) as rig:
        rig.wait_ready()
        conn = station(f"udpout:127.0.0.1:{rig.gcs_port}")
        try:
            assert command(conn, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=ANSWER_S) == 0
            assert command(conn, mavlink.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7, timeout=ANSWER_S) == 0
            assert until(lambda: rig.sim.state.rotation_body_to_ned[2, 2] < -0.5, 20.0), "it did not turn over"
            crashed_s = rig.sim.time_s
            exchanges = rig.endpoint.stats.exchanges
            assert until(lambda: rig.sim.time_s > crashed_s + 3.0, 20.0)
            assert rig.endpoint.stats.exchanges - exchanges >= 2.0 / DT * 0.99
            assert rig.listener.recv_match(type="HEARTBEAT", blocking=True, timeout=ANSWER_S) is not None
        finally:
            conn.close()
        end = rig.sim.state
    assert_finite(end)
    assert end.rotation_body_to_ned[2, 2] < -math.cos(math.radians(25.0))
    assert 0.0 < lowest_depth(end) < 1e-2


def test_the_summaries_print_the_counts_only_when_the_range_was_left() -> None:
    from xsf_sitl.commands.fly import FlySummary
    from xsf_sitl.commands.openloop import OpenLoopSummary
    from xsf_sitl.sitl.endpoint import SitlSummary
    from xsf_sitl.dynamics.simulation import LinearRangeReport
    from xsf_sitl.sitl.vibration import VibrationReport

    inside = LinearRangeReport(0.0, 0.12, "arm2", None)
    outside = LinearRangeReport(0.536, 0.84, "blade2a", 1.004)
    line = ("outside the linear-beam range for 0.536 s from t = 1.004 s; worst blade2a at 0.84 of its length "
            "(range 0.25)")
    summaries = [
        lambda r: FlySummary("m", "flexible", 0, Outcome.DONE, "done", 1.0, 1.0, None, None, None, 0.0, 0.0, 0.0,
                             (0.0, 0.0, 0.0), True, r, VibrationReport((0.0,) * 3, (0.0,) * 3, 0, 0)),
        lambda r: SitlSummary(EndReason.STOPPED, "stopped", 1.0, 1.0, 1, 1, 1, {}, {}, r),
        lambda r: OpenLoopSummary("flexible", 1.0, 1e-4, (0.0, 0.0, 0.0), 0.0, 0.0, 0.0, (0.0,) * 4, 1.0, r),
    ]
    for summary in summaries:
        assert "linear-beam" not in summary(inside).text()
        assert summary(outside).text().count(line) == 1
