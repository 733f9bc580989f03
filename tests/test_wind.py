"""The wind (xsf_sitl/dynamics/wind.py), each part against a reference written here.

References: MIL-F-8785C / MIL-HDBK-1797, low altitude (scale lengths and intensities, in feet and
knots as the standard writes them; the Dryden spectra in spatial frequency, Omega = omega / V); the discrete gust's
1-cosine shape; the sampling theorem (the samples of a continuous process have its spectrum folded about the
sampling rate); Welch's method and its statistics (Welch 1967: an average of K Hann segments at 50 % overlap is
chi-square with 2 K / (1 + 2 rho^2) degrees of freedom, rho the window's overlap correlation); the regularised
incomplete gamma function of scipy.special; the CLI's error convention (exit 2, argparse's one-line message).
"""

from __future__ import annotations

import csv
import math
import subprocess
import sys

import numpy as np
import pytest
from scipy.optimize import curve_fit
from scipy.signal import get_window, welch
from scipy.special import digamma, gammainc, polygamma

from xsf_sitl.dynamics.simulation import Simulation
from xsf_sitl.dynamics.wind import (
    DrydenTurbulence, Gust, WindModel, WindSpec, dryden_parameters, erlang_cdfs, reference_speed_m_s, wind_model,
)
from xsf_sitl.vehicle import default_vehicle_path, load_vehicle
from xsf_sitl.wire.hil import EXCHANGE_PERIOD_S

from .rrd import column, read_rrd

FT, KT = 0.3048, 1852.0 / 3600.0
W20_KT = {"light": 15.0, "moderate": 30.0, "severe": 45.0}  # MIL-F-8785C low altitude: W_20

# The spectral record: moderate turbulence at 10 ft, flying at 30 m/s through still mean air (the reference speed is
# the airspeed, above W_20 = 15.4 m/s), sampled at 50 Hz for 600 s, Welch segments of 50 s (0.02 Hz bins): the
# band 0.1-10 Hz has 495 bins and the corners of the u (0.21 Hz) and v, w spectra (1.6 Hz) lie inside it.
FS_HZ, RECORD_S, SEGMENT_S = 50.0, 600.0, 50.0
AIRSPEED_M_S, ALTITUDE_M = 30.0, 10.0 * FT
BAND_HZ = (0.1, 10.0)
SIGMAS = 5.0  # every statistical check within 5 standard deviations of the estimate (a Gaussian false alarm: 6e-7)


# ------------------------------------------------------------------------------------------- the MIL formulas
def mil_low_altitude(altitude_m: float, level: str) -> tuple[float, float, float, float]:
    """(sigma_u, sigma_w, L_u, L_w) in m/s and m: MIL-F-8785C low altitude, h in ft within [10, 1000]."""
    h = min(max(altitude_m / FT, 10.0), 1000.0)
    sigma_w = 0.1 * W20_KT[level] * KT
    sigma_u = sigma_w / (0.177 + 0.000823 * h) ** 0.4
    length_u = h / (0.177 + 0.000823 * h) ** 1.2
    return sigma_u, sigma_w, length_u * FT, h * FT


def dryden_u(f_hz: np.ndarray, sigma: float, length: float, speed: float) -> np.ndarray:
    """One-sided PSD per Hz of u: Phi_u(Omega) = sigma^2 (2 L / pi) / (1 + (L Omega)^2), Omega = 2 pi f / V,
    S(f) = 2 pi Phi(Omega) / V (so that its integral over f is sigma^2)."""
    omega = 2.0 * np.pi * f_hz / speed
    return 2.0 * np.pi / speed * sigma**2 * (2.0 * length / np.pi) / (1.0 + (length * omega) ** 2)


def dryden_vw(f_hz: np.ndarray, sigma: float, length: float, speed: float) -> np.ndarray:
    """One-sided PSD per Hz of v or w: Phi(Omega) = sigma^2 (L / pi) (1 + 3 (L Omega)^2) / (1 + (L Omega)^2)^2."""
    x = (length * 2.0 * np.pi * f_hz / speed) ** 2
    return 2.0 * np.pi / speed * sigma**2 * (length / np.pi) * (1.0 + 3.0 * x) / (1.0 + x) ** 2


def sampled(psd, f_hz: np.ndarray, *args: float) -> np.ndarray:
    """The PSD of the samples at FS_HZ: the continuous one folded, sum over k of S(|f + k fs|) (400 aliases each
    side: the tail left out is below 1e-5 of the value in the band)."""
    k = np.arange(-400, 401)[:, None]
    return psd(np.abs(f_hz[None, :] + k * FS_HZ), *args).sum(axis=0)


@pytest.mark.parametrize("level", ["light", "moderate", "severe"])
@pytest.mark.parametrize("altitude_m", [0.0, 2.0, 10.0 * FT, 10.0, 50.0, 150.0, 1000.0 * FT, 500.0])
def test_intensities_and_scale_lengths_follow_mil_f_8785c(altitude_m, level):
    sigma_u, sigma_w, length_u, length_w = mil_low_altitude(altitude_m, level)
    p = dryden_parameters(altitude_m, level)
    expected = (sigma_u, sigma_u, sigma_w, length_u, length_u, length_w)
    np.testing.assert_allclose(p, expected, rtol=1e-12)  # the same formulas: rounding only


def test_low_altitude_model_is_isotropic_at_1000_ft():
    # 0.177 + 0.000823 * 1000 = 1: the standard's low-altitude model meets the isotropic one there
    p = dryden_parameters(1000.0 * FT, "moderate")
    assert p.sigma_u_m_s == pytest.approx(p.sigma_w_m_s, rel=1e-12)
    assert p.length_u_m == pytest.approx(1000.0 * FT, rel=1e-12) == p.length_w_m


def test_erlang_cdfs_are_the_incomplete_gamma_function():
    for x in (0.0, 1e-12, 1e-7, 1e-4, 0.01, 0.3, 0.9999, 1.0, 2.5, 40.0):
        np.testing.assert_allclose(erlang_cdfs(x), gammainc([1.0, 2.0, 3.0], x), rtol=1e-13, atol=1e-300)


# ------------------------------------------------------------------------------------------- spectra
@pytest.fixture(scope="module")
def turbulence_record() -> np.ndarray:
    """(n, 3) turbulence samples in NED: north is u (along the flight, no steady wind), east v, down w."""
    model = WindModel(WindSpec(turbulence="moderate"), seed=3)
    position, velocity = np.array([0.0, 0.0, -ALTITUDE_M]), np.array([AIRSPEED_M_S, 0.0, 0.0])
    n = round(RECORD_S * FS_HZ)
    return np.array([model.air_velocity_ned(k / FS_HZ, position, velocity) for k in range(n)])


def welch_statistics(n_samples: int, n_segment: int) -> tuple[float, np.ndarray]:
    """K_eff (the chi-square degrees of freedom / 2 of a Welch bin) and the correlation of the estimates of bins
    0, 1, 2 apart, for Hann segments at 50 % overlap (from the window itself)."""
    w = get_window("hann", n_segment)
    segments = (n_samples - n_segment) // (n_segment // 2) + 1
    overlap = np.dot(w[: n_segment // 2], w[n_segment // 2:]) / np.dot(w, w)
    k_eff = segments / (1.0 + 2.0 * overlap**2)
    n = np.arange(n_segment)
    bins = [abs(np.sum(w**2 * np.exp(-2j * np.pi * lag * n / n_segment))) ** 2 / np.sum(w**2) ** 2 for lag in (0, 1, 2)]
    return k_eff, np.array(bins)


@pytest.mark.parametrize("axis, name", [(0, "u"), (1, "v"), (2, "w")])
def test_turbulence_spectra_match_dryden(turbulence_record, axis, name):
    # Welch PSD of each component against the Dryden spectrum (folded at 50 Hz) over 0.1-10 Hz: (1) a fit of
    # (sigma, L) by least squares on the log-PSD, with the bins' covariance, within SIGMAS of its standard error;
    # (2) in 6 log-spaced bands the mean PSD within SIGMAS of its statistical spread, sqrt(sum of the bins'
    # correlations / (m^2 K_eff)).  Both tolerances follow from the record length (K_eff = 21 here).
    sigma_u, sigma_w, length_u, length_w = mil_low_altitude(ALTITUDE_M, "moderate")
    psd, sigma, length = {"u": (dryden_u, sigma_u, length_u), "v": (dryden_vw, sigma_u, length_u),
                          "w": (dryden_vw, sigma_w, length_w)}[name]
    n_segment = round(SEGMENT_S * FS_HZ)
    f, estimate = welch(turbulence_record[:, axis], fs=FS_HZ, window="hann", nperseg=n_segment)
    band = (f >= BAND_HZ[0]) & (f <= BAND_HZ[1])
    f, estimate = f[band], estimate[band]
    k_eff, rho = welch_statistics(len(turbulence_record), n_segment)
    lag = np.abs(np.subtract.outer(np.arange(f.size), np.arange(f.size)))
    correlation = np.where(lag < 3, rho[np.minimum(lag, 2)], 0.0)

    # (1) ln of a chi-square_{2K}/2K estimate: mean psi(K) - ln K, variance psi'(K)
    log_bias, log_var = digamma(k_eff) - math.log(k_eff), float(polygamma(1, k_eff))
    fit, cov = curve_fit(lambda ff, s, ll: np.log(sampled(psd, ff, s, ll, AIRSPEED_M_S)) + log_bias, f,
                         np.log(estimate), p0=(0.8 * sigma, 1.3 * length), sigma=log_var * correlation,
                         absolute_sigma=True)
    error = np.sqrt(np.diag(cov))
    assert abs(fit[0] - sigma) < SIGMAS * error[0], (name, fit[0], sigma, error[0])
    assert abs(fit[1] - length) < SIGMAS * error[1], (name, fit[1], length, error[1])
    assert error[0] < 0.05 * sigma and error[1] < 0.1 * length  # the record resolves them: a real check

    # (2) band by band
    reference = sampled(psd, f, sigma, length, AIRSPEED_M_S)
    edges = np.geomspace(*BAND_HZ, 7)
    for lo, hi in zip(edges[:-1], edges[1:]):
        inside = (f >= lo) & (f < hi)
        m = int(inside.sum())
        spread = math.sqrt(correlation[:m, :m].sum() / (m * m * k_eff))
        ratio = estimate[inside].mean() / reference[inside].mean()
        assert abs(ratio - 1.0) < SIGMAS * spread, (name, lo, hi, ratio, spread)


def test_turbulence_variance_is_sigma_squared(turbulence_record):
    # The record's variance against sigma^2: the u component's correlation time L_u / V = 0.77 s makes the
    # variance estimate's relative standard deviation about sqrt(2 * 2 L / (V T)) = 7 %; v, w have shorter ones.
    sigma_u, sigma_w, length_u, _ = mil_low_altitude(ALTITUDE_M, "moderate")
    spread = math.sqrt(4.0 * length_u / AIRSPEED_M_S / RECORD_S)
    np.testing.assert_allclose(turbulence_record.var(axis=0) / np.array([sigma_u, sigma_u, sigma_w]) ** 2, 1.0,
                               atol=SIGMAS * spread)


def test_first_sample_is_drawn_from_the_stationary_distribution():
    # The first call of many models (seeds 0..1999) at t = 0: the components' variances are sigma^2 at once
    # (no start-up transient).  2000 draws: relative standard deviation of a variance sqrt(2 / 2000) = 3.2 %.
    p = dryden_parameters(ALTITUDE_M, "severe")
    first = np.array([WindModel(WindSpec(turbulence="severe"), seed=s).air_velocity_ned(
        0.0, np.array([0.0, 0.0, -ALTITUDE_M]), np.zeros(3)) for s in range(2000)])
    sigmas = np.array([p.sigma_u_m_s, p.sigma_v_m_s, p.sigma_w_m_s])
    np.testing.assert_allclose(first.var(axis=0) / sigmas**2, 1.0, atol=SIGMAS * math.sqrt(2.0 / 2000))


# ------------------------------------------------------------------------------------------- reference speed, axes
def test_hovering_vehicle_sees_turbulence_carried_at_w20():
    # Documented choice: V = max(airspeed, W_20).  A vehicle at rest and one flying at exactly W_20 see the same
    # turbulence sample for sample (same seed); one flying faster does not.
    w20 = W20_KT["light"] * KT
    assert reference_speed_m_s(0.0, "light") == pytest.approx(w20, rel=1e-15)
    assert reference_speed_m_s(2.0 * w20, "light") == 2.0 * w20

    def series(speed: float) -> np.ndarray:
        model = WindModel(WindSpec(turbulence="light"), seed=5)
        position, velocity = np.array([0.0, 0.0, -20.0]), np.array([0.0, speed, 0.0])
        return np.array([model.air_velocity_ned(k * EXCHANGE_PERIOD_S, position, velocity) for k in range(200)])

    np.testing.assert_array_equal(series(0.0), series(w20))
    assert np.abs(series(2.0 * w20) - series(0.0))[1:].min() > 0.0


def test_turbulence_axes_follow_the_steady_wind():
    # u along the steady wind's horizontal direction, v 90 degrees right of it, w down: a steady wind to the east
    # gives the turbulence of a wind to the north turned by +90 degrees about down (N, E, D) -> (-E, N, D).
    def turbulence(steady):
        model = WindModel(WindSpec(steady_ned_m_s=steady, turbulence="moderate"), seed=9)
        pos, vel = np.array([0.0, 0.0, -15.0]), np.zeros(3)
        return np.array([model.air_velocity_ned(k * 0.01, pos, vel) for k in range(50)]) - np.array(steady)

    north, east = turbulence((4.0, 0.0, 0.0)), turbulence((0.0, 4.0, 0.0))
    np.testing.assert_allclose(east, np.column_stack([-north[:, 1], north[:, 0], north[:, 2]]), atol=1e-12)


# ------------------------------------------------------------------------------------------- gusts, steady, seeds
def test_gust_shape_and_timing_are_exact():
    # v(t) = V_m / 2 (1 - cos(2 pi (t - t0) / D)) for t0 <= t <= t0 + D, else 0; two gusts add; the steady wind
    # under them.  At the exchange instants and at the gust's own landmarks (start, quarter, peak, end).
    steady = np.array([1.0, -2.0, 0.5])
    gusts = [Gust((3.0, 0.0, -1.0), start_s=0.5, duration_s=0.8), Gust((0.0, 2.0, 0.0), start_s=1.0, duration_s=0.3)]
    model = WindModel(WindSpec(steady_ned_m_s=tuple(steady), gusts=tuple(gusts)))
    times = sorted({*(k * EXCHANGE_PERIOD_S for k in range(501)), 0.5, 0.7, 0.9, 1.3, 1.15})
    for t in times:
        expected = steady.copy()
        for g in gusts:
            if g.start_s <= t <= g.start_s + g.duration_s:
                expected += np.array(g.amplitude_ned_m_s) / 2 * (1 - math.cos(2 * math.pi * (t - g.start_s) / g.duration_s))
        np.testing.assert_allclose(model.air_velocity_ned(t, np.zeros(3), np.zeros(3)), expected, rtol=0, atol=1e-12)
    g = gusts[0]
    assert g.shape(0.5) == 0.0 and g.shape(0.9) == 1.0 and abs(g.shape(1.3)) < 1e-15
    assert g.shape(0.5 - 1e-9) == 0.0 and g.shape(1.3 + 1e-9) == 0.0
    assert g.shape(0.7) == pytest.approx(0.5, abs=1e-15)


def test_steady_wind_is_the_steady_value():
    model = wind_model(WindSpec(steady_ned_m_s=(3.0, -1.5, 0.25)))
    for k in range(100):
        wind = model.air_velocity_ned(0.01 * k, np.array([0.0, 0.0, -k]), np.array([k, 0.0, 0.0]))
        assert wind.tolist() == [3.0, -1.5, 0.25]


def test_same_seed_same_series_other_seed_another():
    def series(seed: int) -> np.ndarray:
        model = WindModel(WindSpec(steady_ned_m_s=(2.0, 0.0, 0.0), turbulence="severe"), seed=seed)
        return np.array([model.air_velocity_ned(k * EXCHANGE_PERIOD_S, np.array([0.0, 0.0, -5.0 - 0.01 * k]),
                                                np.array([1.0, 0.0, -0.5])) for k in range(300)])

    np.testing.assert_array_equal(series(7), series(7))
    assert np.abs(series(7) - series(8)).min() > 0.0


def test_same_time_again_gives_the_same_value_and_time_never_goes_back():
    model = WindModel(WindSpec(turbulence="light"), seed=1)
    pos, vel = np.array([0.0, 0.0, -5.0]), np.zeros(3)
    first = model.air_velocity_ned(0.2, pos, vel)
    np.testing.assert_array_equal(model.air_velocity_ned(0.2, pos + 1.0, vel + 3.0), first)
    with pytest.raises(ValueError, match="steps forward only"):
        model.air_velocity_ned(0.1, pos, vel)


def test_no_wind_builds_no_model_and_bad_specs_are_refused():
    assert wind_model(None) is None
    assert wind_model(WindSpec()) is None
    assert wind_model(WindSpec(gusts=(Gust((0.0, 0.0, 0.0), 1.0, 1.0),))) is None
    assert wind_model(WindSpec(turbulence="light")) is not None
    with pytest.raises(ValueError, match="unknown turbulence"):
        WindSpec(turbulence="strong")
    with pytest.raises(ValueError, match="unknown turbulence"):
        DrydenTurbulence("strong", np.random.default_rng(0))
    with pytest.raises(ValueError, match="duration"):
        Gust((1.0, 0.0, 0.0), 0.0, 0.0)
    with pytest.raises(ValueError, match="start"):
        Gust((1.0, 0.0, 0.0), -1.0, 1.0)
    with pytest.raises(ValueError, match="3 finite numbers"):
        WindSpec(steady_ned_m_s=(1.0, math.nan, 0.0))


# ------------------------------------------------------------------------------------------- in the simulation
@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle(default_vehicle_path())


def test_simulation_state_holds_the_wind_at_its_time(vehicle, tmp_path):
    # State.wind_ned_m_s (and the context's) at every exchange is the gust formula at the state's time, and the
    # Rerun series wind_m_s records it.
    from xsf_sitl.recording.recorder import Recorder

    gust = Gust((0.0, 4.0, -1.0), start_s=0.02, duration_s=0.1)
    sim = Simulation(vehicle, "rigid", wind=wind_model(WindSpec(steady_ned_m_s=(2.0, 0.0, 0.0), gusts=(gust,))))
    states = [sim.state]
    with Recorder(sim, tmp_path / "wind.rrd") as recorder:
        recorder.log_state(states[0])
        for _ in range(40):
            states.append(sim.step([0.5] * 4, [0.0, 0.0], EXCHANGE_PERIOD_S))
            recorder.log_state(states[-1])
    for s in states:
        fraction = (1 - math.cos(2 * math.pi * (s.time_s - 0.02) / 0.1)) / 2 if 0.02 <= s.time_s <= 0.12 else 0.0
        np.testing.assert_allclose(s.wind_ned_m_s, [2.0, 4.0 * fraction, -fraction], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(sim.context.wind_ned_m_s, states[-1].wind_ned_m_s)
    assert states[18].wind_ned_m_s[1] > 3.9  # the peak (t = 0.072 s) is in the run: a real check
    _, recorded = column(read_rrd(tmp_path / "wind.rrd")["/world/series/wind_m_s"], "Scalars:scalars")
    np.testing.assert_array_equal(np.array(recorded), [s.wind_ned_m_s for s in states])


def test_zero_wind_model_changes_nothing(vehicle):
    # A wind model of still air (built directly: wind_model() would give None) sets zeros: every state as without
    # one, bit for bit.
    runs = []
    for wind in (None, WindModel(WindSpec())):
        sim = Simulation(vehicle, "rigid", wind=wind)
        runs.append([sim.step([0.6] * 4, [0.2, -0.1], EXCHANGE_PERIOD_S) for _ in range(30)])
    for a, b in zip(*runs):
        for name in ("position_ned_m", "velocity_ned_m_s", "attitude_wxyz", "angular_velocity_frd_rad_s",
                     "rotor_speed_rad_s", "wind_ned_m_s"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


# ------------------------------------------------------------------------------------------- the CLI
def run_cli(*args: str, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "xsf_sitl", *args], capture_output=True, text=True, timeout=120,
                          cwd=cwd)


def test_simulate_writes_wind_and_thrust_columns(vehicle, tmp_path):
    # --wind 3,0,0: every row's wind columns are 3, 0, 0 exactly; the thrust columns are the blade elements' thrust:
    # once a rotor is past 300 rad/s, between 0.8 and 1.4 times k_L w^2 of its speed column (on the ground: ground
    # effect up to 4/3 at z = R/2, the inflow lagging the spin-up, the 3 m/s edgewise wind a few per cent).
    path = tmp_path / "wind.csv"
    proc = run_cli("simulate", "--model", "rigid", "--duration", "0.1", "--wind", "3,0,0", "--csv", str(path))
    assert proc.returncode == 0, proc.stderr
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 26
    assert list(rows[0])[-7:] == ["wind_n_m_s", "wind_e_m_s", "wind_d_m_s", *(f"rotor{j}_thrust_n" for j in range(1, 5))]
    checked = 0
    for row in rows:
        assert (row["wind_n_m_s"], row["wind_e_m_s"], row["wind_d_m_s"]) == ("3", "0", "0")
        for j in range(1, 5):
            speed = float(row[f"rotor{j}_speed_rad_s"])
            if speed > 300.0:
                checked += 1
                ratio = float(row[f"rotor{j}_thrust_n"]) / (vehicle.rotor.lift_coefficient_n_s2 * speed**2)
                assert 0.8 < ratio < 1.4, (row["time_s"], j, ratio)
    assert checked >= 20 and float(rows[-1]["rotor1_thrust_n"]) > 1.0  # spun up: a real check


BAD_FLAGS = [
    ("--wind", "3,0", "argument --wind: expected N,E,D (m/s): 3 comma-separated finite numbers, got '3,0'"),
    ("--wind", "1,x,0", "argument --wind: expected N,E,D (m/s)"),
    ("--wind", "inf,0,0", "argument --wind: expected N,E,D (m/s)"),
    ("--turbulence", "strong", "argument --turbulence: invalid choice: 'strong'"),
    ("--gust", "1,0,0,2", "argument --gust: expected N,E,D,START_S,DURATION_S: 5 comma-separated finite numbers"),
    ("--gust", "1,0,0,2,0", "argument --gust: a gust's duration must be positive and finite, got 0.0 s"),
    ("--gust", "1,0,0,-1,1", "argument --gust: a gust's start must be a finite time >= 0 s, got -1.0"),
]


@pytest.mark.parametrize("command", [["simulate"], ["fly", "hover"], ["compare", "hover"], ["serve"]])
@pytest.mark.parametrize("flag, value, message", BAD_FLAGS)
def test_bad_wind_flags_are_argument_errors(command, flag, value, message, capsys):
    # in-process, the CLI's own entry point: argparse's exit 2 and its one-line message, before anything runs
    from xsf_sitl.commands.cli import main

    with pytest.raises(SystemExit) as exit_:
        main([*command, f"{flag}={value}"])
    assert exit_.value.code == 2
    assert message in capsys.readouterr().err.splitlines()[-1]


def test_bad_wind_flag_exits_2_from_the_command_line(tmp_path):
    proc = run_cli("simulate", "--csv", "t.csv", "--gust", "1,0,0,2,0", cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.splitlines()[-1] == (
        "xsf-sitl simulate: error: argument --gust: a gust's duration must be positive and finite, got 0.0 s, "
        "in '1,0,0,2,0'")
    assert not list(tmp_path.iterdir())  # nothing ran, nothing written
