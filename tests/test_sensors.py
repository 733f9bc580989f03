"""Sensor models and geodesy against external references: each test names its reference and why its tolerance.

References: the definition of specific force (Titterton & Weston, "Strapdown Inertial Navigation Technology",
3.2) with standard gravity 9.80665 m/s^2; rigid-body kinematics (centripetal -w^2 r, tangential alpha x r, the
vector triple product); the accelerometer tilt relations; the ICAO / US Standard Atmosphere 1976 table and the
hydrostatic equation; WGS-84 radii of curvature (NIMA TR8350.2); NOAA's published WMM2025 test values; the IGRF-14
field at home; PX4's GPS requirements (EKF2_REQ_EPH/EPV/NSATS).  Statistical tests use fixed seeds and state their
sample counts.
"""

from __future__ import annotations

import datetime
import itertools
import math
import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from pygeomag import GeoMag

from xsf_sitl.wire.geodesy import (
    DEFAULT_HOME,
    WGS84_A_M,
    WGS84_E2,
    Home,
    geodetic_to_ned,
    isa_pressure_altitude_m,
    isa_pressure_pa,
    isa_temperature_k,
    ned_to_geodetic,
)
from xsf_sitl.dynamics.rotation import quat_from_euler
from xsf_sitl.sitl import sensors as sensors_module
from xsf_sitl.sitl.sensors import DEFAULT_EPOCH_YEAR, GpsSample, SensorSuite
from xsf_sitl.dynamics.simulation import Simulation, State
from xsf_sitl.vehicle import GRAVITY_M_S2, VehicleError, default_vehicle_path, load_vehicle

DT = 0.004  # PX4's SITL IMU step (250 Hz)


@pytest.fixture(scope="module")
def xsf():
    return load_vehicle(default_vehicle_path())


def make_state(**values) -> State:
    """A hand-made State: at the origin, level, at rest, unless told otherwise."""
    fields = {
        "time_s": 0.0,
        "position_ned_m": np.zeros(3),
        "velocity_ned_m_s": np.zeros(3),
        "acceleration_ned_m_s2": np.zeros(3),
        "attitude_wxyz": np.array([1.0, 0.0, 0.0, 0.0]),
        "angular_velocity_frd_rad_s": np.zeros(3),
        "angular_acceleration_frd_rad_s2": np.zeros(3),
        "modal_coords": np.zeros(0),
        "modal_rates": np.zeros(0),
        "arm_tip_deflection_m": np.zeros((4, 2)),
        "blade_tip_deflection_m": np.zeros((4, 2, 2)),
        "rotor_speed_rad_s": np.zeros(4),
        "rotor_azimuth_rad": np.zeros(4),
        "swivel_rad": np.zeros(4),
        "rotor_thrust_n": np.zeros(4),
        "rotor_torque_nm": np.zeros(4),
        "rotor_inflow_m_s": np.zeros(4),
    }
    fields.update({k: np.asarray(v, dtype=float) if k != "time_s" else float(v) for k, v in values.items()})
    return State(**fields)


def quiet(vehicle, **sensors):
    """The vehicle with every sensor error off except those given."""
    zero = {
        name: 0.0
        for name in (
            "accel_noise_density_m_s2_rthz", "accel_bias_random_walk_m_s3_rthz", "accel_turn_on_bias_m_s2",
            "gyro_noise_density_rad_s_rthz", "gyro_bias_random_walk_rad_s2_rthz", "gyro_turn_on_bias_rad_s",
            "baro_noise_pa", "baro_bias_random_walk_pa_s_rthz", "baro_temperature_noise_k", "mag_noise_tesla",
            "gps_horizontal_noise_m", "gps_vertical_noise_m", "gps_white_noise_m", "gps_velocity_noise_m_s",
        )
    }
    zero.update(sensors)
    return vehicle.with_changes(sensors=zero)


# ----------------------------------------------------------------------------------------------------------------
# IMU: specific force and rates


def test_imu_at_rest_on_the_ground_measures_minus_g(xsf):
    # Specific force at rest is -g (up) in a level body: (0, 0, -9.80665) m/s^2.  1e-3 m/s^2: after 0.1 s on its
    # feet the vehicle is still settling on the landing-gear springs (its acceleration is ~1e-13 here, so the margin
    # is wide); the rates of a vehicle at rest are zero to round-off.
    sim = Simulation(xsf)
    state = sim.step([0.0] * 4, [0.0, 0.0], 0.1)
    sample = SensorSuite(xsf, noise=False).imu(state, DT)
    np.testing.assert_allclose(sample.accel_frd_m_s2, [0.0, 0.0, -GRAVITY_M_S2], atol=1e-3)
    np.testing.assert_allclose(sample.gyro_frd_rad_s, 0.0, atol=1e-9)
    # ISA temperature at the board (85 m + 15 cm): 288.15 - 0.0065 h K, exact formula, 1e-9 K.
    altitude = DEFAULT_HOME.altitude_m - (state.position_ned_m[2] + xsf.imu.position_m[2])
    assert sample.temperature_c == pytest.approx(15.0 - 0.0065 * altitude, abs=1e-9)


def test_centripetal_specific_force_on_a_spinning_body(xsf):
    # A point at r on a body spinning at w about z (body and origin otherwise at rest) accelerates by -w^2 r_perp
    # (uniform circular motion); the accelerometer adds -g along z.  Exact arithmetic: 1e-12 relative.
    r = np.array([0.1, 0.05, -0.02])
    vehicle = xsf.with_changes(imu={"position_m": tuple(r)})
    suite = SensorSuite(vehicle, noise=False)
    w = 20.0
    sample = suite.imu(make_state(angular_velocity_frd_rad_s=[0.0, 0.0, w]), DT)
    expected = np.array([-w**2 * r[0], -w**2 * r[1], -GRAVITY_M_S2])
    np.testing.assert_allclose(sample.accel_frd_m_s2, expected, rtol=1e-12)
    np.testing.assert_allclose(sample.gyro_frd_rad_s, [0.0, 0.0, w], rtol=1e-15)


def test_tangential_and_general_rotation_specific_force(xsf):
    # Angular acceleration alpha alone: a = alpha x r (tangential).  A general omega: omega x (omega x r) =
    # omega (omega . r) - |omega|^2 r (vector triple product, BAC-CAB).  Exact arithmetic: 1e-12.
    r = np.array([0.1, -0.03, 0.04])
    suite = SensorSuite(xsf.with_changes(imu={"position_m": tuple(r)}), noise=False)
    alpha = 50.0
    sample = suite.imu(make_state(angular_acceleration_frd_rad_s2=[0.0, 0.0, alpha]), DT)
    np.testing.assert_allclose(sample.accel_frd_m_s2, [-alpha * r[1], alpha * r[0], -GRAVITY_M_S2], rtol=1e-12)

    omega = np.array([3.0, -4.0, 12.0])
    sample = suite.imu(make_state(angular_velocity_frd_rad_s=omega), DT)
    expected = omega * (omega @ r) - (omega @ omega) * r + np.array([0.0, 0.0, -GRAVITY_M_S2])
    np.testing.assert_allclose(sample.accel_frd_m_s2, expected, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("roll_deg, pitch_deg, yaw_deg", [(30.0, 0.0, 0.0), (0.0, -20.0, 0.0), (25.0, 40.0, 135.0)])
def test_tilted_at_rest_gives_the_tilt_sensing_relations(xsf, roll_deg, pitch_deg, yaw_deg):
    # A static accelerometer at roll phi, pitch theta (any yaw) reads f = g (sin theta, -cos theta sin phi,
    # -cos theta cos phi) in FRD: the standard tilt-sensing relations.  Exact: 1e-12 m/s^2.
    phi, theta = math.radians(roll_deg), math.radians(pitch_deg)
    quat = quat_from_euler(phi, theta, math.radians(yaw_deg))
    sample = SensorSuite(xsf, noise=False).imu(make_state(attitude_wxyz=quat), DT)
    g = GRAVITY_M_S2
    expected = [g * math.sin(theta), -g * math.cos(theta) * math.sin(phi), -g * math.cos(theta) * math.cos(phi)]
    np.testing.assert_allclose(sample.accel_frd_m_s2, expected, atol=1e-12)


def test_imu_saturates_at_its_ranges(xsf):
    # Datasheet behaviour: outputs clip at the full scale (+-16 g, +-2000 deg/s in the vehicle file).
    cfg = xsf.sensors
    state = make_state(acceleration_ned_m_s2=[300.0, 0.0, 0.0], angular_velocity_frd_rad_s=[-50.0, 0.0, 1.0])
    sample = SensorSuite(quiet(xsf), noise=False).imu(state, DT)
    assert sample.accel_frd_m_s2[0] == cfg.accel_range_m_s2 == pytest.approx(16.0 * GRAVITY_M_S2)
    assert sample.gyro_frd_rad_s[0] == -cfg.gyro_range_rad_s == pytest.approx(-math.radians(2000.0))
    assert sample.gyro_frd_rad_s[2] == 1.0


def test_truth_outputs_for_the_ground_truth_message(xsf):
    # HIL_STATE_QUATERNION's truth: the noise-free specific force (not clipped: 30 g here) and the body origin's
    # geodetic position, the same conversion as the GPS's without its delay and noise (exact: 1e-12).
    suite = SensorSuite(xsf)
    state = make_state(acceleration_ned_m_s2=[0.0, 0.0, -300.0], position_ned_m=[12.0, -5.0, -30.0])
    np.testing.assert_allclose(suite.true_specific_force(state), [0.0, 0.0, -300.0 - GRAVITY_M_S2], rtol=1e-15)
    assert suite.geodetic(state) == pytest.approx(ned_to_geodetic([12.0, -5.0, -30.0], DEFAULT_HOME), abs=1e-12)
    assert suite.geodetic(state)[2] == pytest.approx(DEFAULT_HOME.altitude_m + 30.0, abs=1e-3)


def test_imu_white_noise_matches_its_density(xsf):
    # Discrete white noise of a density sigma_c (per sqrt(Hz)) sampled every dt has sigma_c / sqrt(dt) (Kalibr IMU
    # noise model).  n = 5000 samples x 3 axes pooled: the sample std's relative standard error is
    # 1 / sqrt(2 (n - 1)) = 0.58 %, so 5 % is over 8 standard errors (never fails by chance with a right model,
    # always fails with a wrong factor such as sqrt(2) or dt instead of sqrt(dt)).
    cfg = xsf.sensors
    vehicle = quiet(
        xsf,
        accel_noise_density_m_s2_rthz=cfg.accel_noise_density_m_s2_rthz,
        gyro_noise_density_rad_s_rthz=cfg.gyro_noise_density_rad_s_rthz,
    )
    suite = SensorSuite(vehicle, seed=3)
    state = make_state()
    samples = [suite.imu(state, DT) for _ in range(5000)]
    accel = np.array([s.accel_frd_m_s2 for s in samples]) - [0.0, 0.0, -GRAVITY_M_S2]
    gyro = np.array([s.gyro_frd_rad_s for s in samples])
    assert np.std(accel) == pytest.approx(cfg.accel_noise_density_m_s2_rthz / math.sqrt(DT), rel=0.05)
    assert np.std(gyro) == pytest.approx(cfg.gyro_noise_density_rad_s_rthz / math.sqrt(DT), rel=0.05)
    assert abs(np.mean(accel)) < 5.0 * np.std(accel) / math.sqrt(accel.size)  # zero-mean (5 standard errors)


def test_imu_bias_random_walk_steps_match_their_density(xsf):
    # With only the random walk on, consecutive samples differ by exactly the bias step, sigma_rw sqrt(dt) N(0, 1).
    # n = 4999 differences x 3 axes: relative standard error 0.58 %, tolerance 5 % (as above).
    cfg = xsf.sensors
    vehicle = quiet(
        xsf,
        accel_bias_random_walk_m_s3_rthz=cfg.accel_bias_random_walk_m_s3_rthz,
        gyro_bias_random_walk_rad_s2_rthz=cfg.gyro_bias_random_walk_rad_s2_rthz,
    )
    suite = SensorSuite(vehicle, seed=4)
    state = make_state()
    samples = [suite.imu(state, DT) for _ in range(5000)]
    accel_steps = np.diff([s.accel_frd_m_s2 for s in samples], axis=0)
    gyro_steps = np.diff([s.gyro_frd_rad_s for s in samples], axis=0)
    assert np.std(accel_steps) == pytest.approx(cfg.accel_bias_random_walk_m_s3_rthz * math.sqrt(DT), rel=0.05)
    assert np.std(gyro_steps) == pytest.approx(cfg.gyro_bias_random_walk_rad_s2_rthz * math.sqrt(DT), rel=0.05)


def test_imu_turn_on_bias_is_constant_and_of_its_sigma(xsf):
    # Turn-on bias: drawn once per suite, then constant.  300 seeds x 3 axes = 900 draws: relative standard error of
    # the std 2.4 %, tolerance 12 % (5 standard errors).
    cfg = xsf.sensors
    vehicle = quiet(
        xsf, accel_turn_on_bias_m_s2=cfg.accel_turn_on_bias_m_s2, gyro_turn_on_bias_rad_s=cfg.gyro_turn_on_bias_rad_s
    )
    state = make_state()
    accel, gyro = [], []
    for seed in range(300):
        suite = SensorSuite(vehicle, seed=seed)
        first, second = suite.imu(state, DT), suite.imu(state, DT)
        np.testing.assert_array_equal(first.accel_frd_m_s2, second.accel_frd_m_s2)
        accel.append(first.accel_frd_m_s2 - [0.0, 0.0, -GRAVITY_M_S2])
        gyro.append(first.gyro_frd_rad_s)
    assert np.std(accel) == pytest.approx(cfg.accel_turn_on_bias_m_s2, rel=0.12)
    assert np.std(gyro) == pytest.approx(cfg.gyro_turn_on_bias_rad_s, rel=0.12)


def _run(suite: SensorSuite, states: list[State], with_gps: bool) -> list[tuple]:
    out = []
    for state in states:
        imu = suite.imu(state, DT)
        row = (imu.accel_frd_m_s2, imu.gyro_frd_rad_s, suite.baro(state).pressure_pa, suite.mag(state).field_frd_tesla)
        if with_gps:
            fix = suite.gps(state)
            row += ((fix.latitude_deg, fix.altitude_m) if fix else None,)
        out.append(row)
    return out


def test_same_seed_same_outputs_and_streams_are_independent(xsf):
    # Determinism is exact: same seed and same calls -> bit-identical samples; another seed -> different noise;
    # calling the GPS as well leaves the IMU, baro and mag streams unchanged (one child stream per sensor).
    states = [make_state(time_s=k * DT, position_ned_m=[0.01 * k, 0.0, -0.02 * k]) for k in range(100)]
    a = _run(SensorSuite(xsf, seed=7), states, with_gps=True)
    b = _run(SensorSuite(xsf, seed=7), states, with_gps=True)
    c = _run(SensorSuite(xsf, seed=8), states, with_gps=True)
    d = _run(SensorSuite(xsf, seed=7), states, with_gps=False)
    for ra, rb, rc, rd in zip(a, b, c, d):
        for va, vb, vd in zip(ra[:4], rb[:4], rd[:4]):
            np.testing.assert_array_equal(va, vb)
            np.testing.assert_array_equal(va, vd)
        assert ra[4] == rb[4]
        assert not np.array_equal(ra[0], rc[0])
        assert ra[2] != rc[2]


# ----------------------------------------------------------------------------------------------------------------
# Barometer and the ISA


@pytest.mark.parametrize(
    "altitude_m, pressure_pa, temperature_k",
    [(0.0, 101325.0, 288.15), (1000.0, 89874.6, 281.65), (5000.0, 54019.9, 255.65), (11000.0, 22632.1, 216.65)],
)
def test_isa_matches_the_standard_atmosphere_table(altitude_m, pressure_pa, temperature_k):
    # US Standard Atmosphere 1976 / ICAO Doc 7488 table values (geopotential altitude).  1e-4 relative: the table
    # has 6 significant figures and the formula's constants (2.25577e-5, 5.25588) are rounded to 6 as well.
    assert isa_pressure_pa(altitude_m) == pytest.approx(pressure_pa, rel=1e-4)
    assert isa_temperature_k(altitude_m) == pytest.approx(temperature_k, abs=1e-9)


def test_pressure_altitude_inverts_the_isa():
    # Round trip over the troposphere, 1e-6 m: both directions are closed-form, the error is round-off (~1e-9 m).
    for h in np.linspace(-400.0, 11000.0, 47):
        assert isa_pressure_altitude_m(isa_pressure_pa(h)) == pytest.approx(h, abs=1e-6)


def test_baro_follows_the_hydrostatic_equation(xsf):
    # dp/dh = -rho g with rho = p / (R T), R = 287.053 J/(kg K) (ideal gas, dry air): a 10 m climb at 85 m lowers
    # the pressure by about 119 Pa.  0.2 %: rho changes by 0.1 % over the 10 m, the rest is exact.
    suite = SensorSuite(xsf, noise=False)
    low, high = suite.baro(make_state()), suite.baro(make_state(position_ned_m=[0.0, 0.0, -10.0]))
    board = DEFAULT_HOME.altitude_m - xsf.imu.position_m[2]
    assert low.pressure_altitude_m == pytest.approx(board, abs=1e-6)  # pressure altitude = true altitude, no noise
    assert high.pressure_altitude_m - low.pressure_altitude_m == pytest.approx(10.0, abs=1e-6)
    rho = low.pressure_pa / (287.053 * (low.temperature_c + 273.15))
    assert high.pressure_pa - low.pressure_pa == pytest.approx(-rho * GRAVITY_M_S2 * 10.0, rel=2e-3)


def test_baro_noise_is_never_stale_and_of_its_sigma(xsf):
    # PX4 flags a sensor that gives one value 100 times in a row (DataValidator).  As the float32 hPa of HIL_SENSOR
    # (resolution 6e-5 hPa, 1/200 of the noise) two consecutive samples are equal with probability ~1/700, so a
    # run of k equal values has odds ~2000 / 700^(k-1) in 2000 samples: this seed has one run of 3; 5 is the bound.
    # 2000 samples 4 ms apart: the drift over 8 s (0.1 Pa/sqrt(s) x sqrt(8 s) = 0.3 Pa) is small next to the
    # 1.2 Pa noise; std within 10 % (relative standard error 1.6 %, plus the drift's share).
    suite = SensorSuite(xsf, seed=5)
    pressures = np.array([suite.baro(make_state(time_s=k * DT)).pressure_pa for k in range(2000)])
    hpa = (pressures / 100.0).astype(np.float32)
    longest, run = 1, 1
    for previous, value in itertools.pairwise(hpa):
        run = run + 1 if value == previous else 1
        longest = max(longest, run)
    assert longest < 5
    assert np.std(pressures) == pytest.approx(xsf.sensors.baro_noise_pa, rel=0.1)


# ----------------------------------------------------------------------------------------------------------------
# Geodesy


def test_ned_geodetic_round_trip_over_a_kilometre():
    # Exact conversions both ways: the round trip is limited by ECEF round-off (6.4e6 m x 1e-16 ~ 1e-9 m); 1e-6 m.
    rng = np.random.default_rng(11)
    for ned in rng.uniform(-1000.0, 1000.0, size=(50, 3)):
        back = geodetic_to_ned(*ned_to_geodetic(ned, DEFAULT_HOME), DEFAULT_HOME)
        np.testing.assert_allclose(back, ned, atol=1e-6)
    lat, lon, alt = ned_to_geodetic([0.0, 0.0, 0.0], DEFAULT_HOME)
    assert (lat, lon) == pytest.approx((DEFAULT_HOME.latitude_deg, DEFAULT_HOME.longitude_deg), abs=1e-12)
    assert alt == pytest.approx(DEFAULT_HOME.altitude_m, abs=1e-8)


def _meridian_radius_m(lat_deg: float) -> float:
    """WGS-84 meridian radius of curvature M = a (1 - e^2) / (1 - e^2 sin^2 phi)^1.5 (ellipsoid geometry)."""
    s = math.sin(math.radians(lat_deg))
    return WGS84_A_M * (1.0 - WGS84_E2) / (1.0 - WGS84_E2 * s * s) ** 1.5


def test_a_kilometre_north_changes_latitude_by_the_meridian_radius():
    # Along a meridian, d(phi) = ds / M(phi).  M grows by 10 m over the kilometre, so it is taken at the middle
    # latitude (at the start it would be off by 7e-9 deg); the tangent-plane point is 1000 m along the tangent,
    # not the arc (atan vs. its argument: 1e-12 rad).  1e-9 deg = 0.1 mm on the ground.
    home = Home(48.6, 2.4, 0.0)
    lat, lon, alt = ned_to_geodetic([1000.0, 0.0, 0.0], home)
    step = math.degrees(1000.0 / _meridian_radius_m(48.6))
    step = math.degrees(1000.0 / _meridian_radius_m(48.6 + step / 2.0))
    assert lat - 48.6 == pytest.approx(step, abs=1e-9)
    assert lon == pytest.approx(2.4, abs=1e-12)
    # The tangent plane rises above the ellipsoid by d^2 / (2 M): 7.8 cm at 1 km; 1e-4 m (higher-order terms).
    assert alt == pytest.approx(1000.0**2 / (2.0 * _meridian_radius_m(48.6)), abs=1e-4)


def test_a_kilometre_east_changes_longitude_by_the_parallel_radius():
    # East is tangent to the parallel, whose radius is N cos(phi), N = a / sqrt(1 - e^2 sin^2 phi) (prime vertical):
    # d(lambda) = atan(1000 / (N cos phi)) exactly.  1e-10 deg: round-off only.
    home = Home(48.6, 2.4, 0.0)
    _, lon, _ = ned_to_geodetic([0.0, 1000.0, 0.0], home)
    s = math.sin(math.radians(48.6))
    parallel = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s * s) * math.cos(math.radians(48.6))
    assert lon - 2.4 == pytest.approx(math.degrees(math.atan(1000.0 / parallel)), abs=1e-10)


# ----------------------------------------------------------------------------------------------------------------
# Magnetometer


# NOAA NCEI / BGS, "WMM2025 test values" (published with the model): decimal year, height above the WGS-84
# ellipsoid (km), latitude, longitude (deg), X, Y, Z (nT), declination (deg).
NOAA_WMM2025 = [
    (2025.0, 0.0, 80.0, 0.0, 6521.6, 145.9, 54791.5, 1.28),
    (2025.0, 0.0, 0.0, 120.0, 39677.8, -109.6, -10580.2, -0.16),
    (2025.0, 100.0, -80.0, 240.0, 5907.6, 14780.3, -49540.7, 68.21),
    (2027.5, 0.0, 80.0, 0.0, 6500.8, 294.5, 54869.4, 2.59),
    (2027.5, 0.0, -80.0, 240.0, 6200.7, 15730.3, -51783.7, 68.49),
    (2027.5, 100.0, 0.0, 120.0, 37711.5, -148.7, -9969.8, -0.23),
]


@pytest.mark.parametrize("year, height_km, lat, lon, x, y, z, declination", NOAA_WMM2025)
def test_pygeomag_reproduces_noaa_wmm2025_test_values(year, height_km, lat, lon, x, y, z, declination):
    # The library the magnetometer relies on, against NOAA's own values: they are printed to 0.1 nT and 0.01 deg,
    # so a right model is within half of that; 0.1 nT and 0.01 deg.
    result = GeoMag(coefficients_file="wmm/WMM_2025.COF").calculate(lat, lon, height_km, year)
    assert (result.x, result.y, result.z) == pytest.approx((x, y, z), abs=0.1)
    assert result.d == pytest.approx(declination, abs=0.01)


# IGRF-14 (IAGA, 2024; an independent model from the WMM's) at DEFAULT_HOME (48.617222 N, 2.408611 E, 0.085 km),
# evaluated with pyIGRF14 1.0.4 (not a dependency): (year, F nT, I deg, D deg).
IGRF14_HOME = [(2025.0, 48324.0, 64.175, 1.827), (DEFAULT_EPOCH_YEAR, 48392.7, 64.195, 2.117)]


@pytest.mark.parametrize("year, total_nt, inclination_deg, declination_deg", IGRF14_HOME)
def test_mag_at_home_matches_the_igrf(xsf, year, total_nt, inclination_deg, declination_deg):
    # WMM and IGRF are fitted separately to the same satellite and observatory data; their main fields differ by
    # tens of nT and a few hundredths of a degree in Europe.  100 nT (0.2 %), 0.1 deg: ten times PX4's needs
    # (EKF2_MAG_CHK_STR 0.2 G, EKF2_MAG_CHK_INC 20 deg) made very tight, and far tighter than the ~25 km Paris-Evry
    # difference (70 nT, 0.2 deg of inclination).
    sample = SensorSuite(xsf, noise=False, epoch_year=year).mag(make_state())
    north, east, down = sample.field_frd_tesla * 1e9
    assert math.sqrt(north**2 + east**2 + down**2) == pytest.approx(total_nt, abs=100.0)
    assert math.degrees(math.atan2(down, math.hypot(north, east))) == pytest.approx(inclination_deg, abs=0.1)
    assert math.degrees(math.atan2(east, north)) == pytest.approx(declination_deg, abs=0.1)


class _StoppedClock(datetime.datetime):
    """The UTC clock stopped at 2027-07-02 12:00: 182 days after 1 January of a 365-day year, 2027.4986."""

    @classmethod
    def now(cls, tz: datetime.tzinfo | None = None) -> datetime.datetime:
        return cls(2027, 7, 2, 12, 0, tzinfo=datetime.UTC)


def test_mag_epoch_defaults_to_a_fixed_date_or_the_clocks(xsf, monkeypatch):
    # None takes the date of the UTC clock, here stopped at a date inside WMM-2025's life span (2025.0-2030.0) so
    # that the test checks the same thing in any year; the default, a fixed date, does not read the clock (runs
    # are reproducible).  A day of tolerance: a conversion may count the hours of the date or not.
    monkeypatch.setattr(sensors_module, "datetime", SimpleNamespace(datetime=_StoppedClock, UTC=datetime.UTC))
    dated = SensorSuite(xsf, epoch_year=None)
    assert dated.epoch_year == pytest.approx(2027 + 182 / 365, abs=1.0 / 365)
    np.testing.assert_array_equal(
        dated.earth_field_ned_tesla, SensorSuite(xsf, epoch_year=dated.epoch_year).earth_field_ned_tesla
    )
    assert SensorSuite(xsf).epoch_year == DEFAULT_EPOCH_YEAR != dated.epoch_year


def test_mag_rotates_into_body_axes(xsf):
    # Yawed 90 deg right, body x points east and body y south: FRD components (B_e, -B_n, B_d); any attitude keeps
    # |B|.  Rotations are exact to round-off: 1e-15 T (1e-6 nT).
    suite = SensorSuite(xsf, noise=False)
    b_n, b_e, b_d = suite.earth_field_ned_tesla
    yawed = suite.mag(make_state(attitude_wxyz=quat_from_euler(0.0, 0.0, math.pi / 2))).field_frd_tesla
    np.testing.assert_allclose(yawed, [b_e, -b_n, b_d], atol=1e-15)
    tilted = suite.mag(make_state(attitude_wxyz=quat_from_euler(0.4, -0.7, 2.0))).field_frd_tesla
    assert np.linalg.norm(tilted) == pytest.approx(np.linalg.norm(suite.earth_field_ned_tesla), rel=1e-14)


# ----------------------------------------------------------------------------------------------------------------
# GPS


def _fixes(suite: SensorSuite, states: list[State]) -> list[GpsSample]:
    return [fix for fix in (suite.gps(s) for s in states) if fix is not None]


def test_gps_rate(xsf):
    # 10 Hz from the vehicle file: 20 fixes in 2 s of 4 ms steps, every 0.1 s (to the step time's round-off).
    states = [make_state(time_s=k * DT) for k in range(500)]
    fixes = _fixes(SensorSuite(xsf, seed=1), states)
    assert len(fixes) == round(2.0 * xsf.sensors.gps_rate_hz)
    np.testing.assert_allclose(np.diff([f.time_s for f in fixes]), 1.0 / xsf.sensors.gps_rate_hz, atol=1e-9)


def test_gps_reports_the_truth_of_delay_seconds_ago(xsf):
    # Moving north at 3 m/s with noise off, the fix at t reports 3 (t - delay): the measured latency is the
    # vehicle's 0.11 s.  Steps of 2 ms divide the delay, so it is exact to the time round-off (1e-9 s).
    # A position step at 1.0 s shows in the first fix at or after 1.0 + delay (1.2 s), not in the one at 1.1 s.
    delay, dt = xsf.sensors.gps_delay_s, 0.002
    ramp = [make_state(time_s=k * dt, position_ned_m=[3.0 * k * dt, 0, 0], velocity_ned_m_s=[3.0, 0, 0])
            for k in range(1000)]
    for fix in _fixes(SensorSuite(xsf, noise=False), ramp)[3:]:
        home_ned = geodetic_to_ned(fix.latitude_deg, fix.longitude_deg, fix.altitude_m, DEFAULT_HOME)
        assert fix.time_s - home_ned[0] / 3.0 == pytest.approx(delay, abs=1e-9)
    step = [make_state(time_s=k * dt, position_ned_m=[10.0 if k * dt >= 1.0 else 0.0, 0, 0]) for k in range(1000)]
    fixes = {round(f.time_s, 6): f for f in _fixes(SensorSuite(xsf, noise=False), step)}
    north = {t: geodetic_to_ned(f.latitude_deg, f.longitude_deg, f.altitude_m, DEFAULT_HOME)[0]
             for t, f in fixes.items()}
    assert north[1.1] == pytest.approx(0.0, abs=1e-6)
    assert north[1.2] == pytest.approx(10.0, abs=1e-6)


def test_gps_at_the_origin_is_home_with_the_fields_px4_needs(xsf):
    # Noise off, at the origin: home itself (exact conversion; 1e-7 deg = 1 cm).  The quality fields are the
    # vehicle file's, within PX4's EKF2_REQ_EPH (3 m), EKF2_REQ_EPV (5 m), EKF2_REQ_NSATS (6); a 3D fix.
    fix = SensorSuite(xsf, noise=False).gps(make_state())
    assert fix is not None
    assert fix.latitude_deg == pytest.approx(DEFAULT_HOME.latitude_deg, abs=1e-7)
    assert fix.longitude_deg == pytest.approx(DEFAULT_HOME.longitude_deg, abs=1e-7)
    assert fix.altitude_m == pytest.approx(DEFAULT_HOME.altitude_m, abs=1e-6)
    cfg = xsf.sensors
    assert (fix.eph_m, fix.epv_m, fix.satellites_visible) == (cfg.gps_eph_m, cfg.gps_epv_m, cfg.gps_satellites)
    assert fix.eph_m < 3.0 and fix.epv_m < 5.0 and fix.satellites_visible >= 10 and fix.fix_type == 3
    assert fix.course_over_ground_rad is None and fix.ground_speed_m_s == 0.0


@pytest.mark.parametrize("velocity, course", [((0.0, 5.0, 0.0), math.pi / 2), ((-3.0, -3.0, 1.0), 1.25 * math.pi)])
def test_gps_course_over_ground(xsf, velocity, course):
    # Course: clockwise from true north, [0, 2 pi): east is pi/2, south-west 5 pi/4.  Exact: 1e-12 rad.
    fix = SensorSuite(xsf, noise=False).gps(make_state(velocity_ned_m_s=velocity))
    assert fix.course_over_ground_rad == pytest.approx(course, abs=1e-12)
    assert fix.ground_speed_m_s == pytest.approx(math.hypot(velocity[0], velocity[1]), rel=1e-15)


def test_gps_error_is_a_slow_gauss_markov_plus_white_noise(xsf):
    # 400 independent receivers (seeds) at rest, two fixes 0.1 s apart, north and east pooled (n = 800):
    # - the error of a fix has the stationary std sqrt(sigma_gm^2 + sigma_w^2) = 0.304 m;
    # - two consecutive fixes differ by sqrt(2 sigma_w^2 + 2 sigma_gm^2 (1 - exp(-dt/tau))) = 0.073 m, not the
    #   0.43 m of uncorrelated errors.
    # Relative standard error of a std from 800 samples: 2.5 %; tolerance 12 % (5 standard errors).
    cfg = xsf.sensors
    states = [make_state(time_s=k * 0.1) for k in range(2)]
    first, second = [], []
    for seed in range(400):
        fixes = _fixes(SensorSuite(xsf, seed=seed), states)
        ned = [geodetic_to_ned(f.latitude_deg, f.longitude_deg, f.altitude_m, DEFAULT_HOME) for f in fixes]
        first.append(ned[0][:2])
        second.append(ned[1][:2])
    first, second = np.array(first), np.array(second)
    sigma, white, tau = cfg.gps_horizontal_noise_m, cfg.gps_white_noise_m, cfg.gps_noise_correlation_time_s
    assert np.std(first) == pytest.approx(math.hypot(sigma, white), rel=0.12)
    expected_step = math.sqrt(2.0 * white**2 + 2.0 * sigma**2 * (1.0 - math.exp(-0.1 / tau)))
    assert np.std(second - first) == pytest.approx(expected_step, rel=0.12)


# ----------------------------------------------------------------------------------------------------------------
# The [sensors] table of the vehicle files


def _edited(tmp_path: Path, old: str, new: str) -> Path:
    text = default_vehicle_path().read_text(encoding="utf-8")
    assert old in text
    path = tmp_path / "vehicle.toml"
    path.write_text(text.replace(old, new), encoding="utf-8")
    return path


@pytest.mark.parametrize(
    "old, new, message",
    [
        ("gps_eph_m = 1.0", "gps_eph_m = 3.0", "sensors.gps_eph_m"),
        ("gps_epv_m = 1.5", "gps_epv_m = 5.0", "sensors.gps_epv_m"),
        ("gps_satellites = 12", "gps_satellites = 4", "sensors.gps_satellites"),
        ("gps_rate_hz = 10.0", "gps_rate_hz = 1.0", "sensors.gps_rate_hz"),
        ("gps_delay_s = 0.11", "gps_delay_s = 0.5", "sensors.gps_delay_s"),
        ("gps_rate_hz = 10.0", "gps_rate_hz = 0.0", "sensors.gps_rate_hz must be positive"),
        ("baro_noise_pa = 1.2", "baro_noise_pa = -1.2", "sensors.baro_noise_pa must not be negative"),
        ("accel_range_m_s2 = 156.9064", "accel_range_m_s2 = 9.0", "sensors.accel_range_m_s2"),
        ("gyro_range_rad_s = 34.906585", "gyro_range_rad_s = 1.0", "sensors.gyro_range_rad_s"),
        ("mag_noise_tesla = 3.0e-7", "mag_noise_gauss = 3.0e-3", "sensors.mag_noise_tesla is missing"),
        ("gps_satellites = 12", "gps_satellites = 12\ngps_antenna_m = 0.1", "unknown key(s) in [sensors]"),
        ("[sensors]", "[sensor]", "sensors is missing"),
    ],
)
def test_bad_sensors_table_is_rejected_naming_the_field(tmp_path, old, new, message):
    with pytest.raises(VehicleError, match=re.escape(message)):
        load_vehicle(_edited(tmp_path, old, new))


def test_both_shipped_vehicles_carry_the_same_sensors():
    # The two builds differ only in their structure: same flight controller, same GPS.
    carbon = load_vehicle(default_vehicle_path().with_name("xsf_carbon.toml"))
    assert carbon.sensors == load_vehicle(default_vehicle_path()).sensors
