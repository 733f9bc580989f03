"""The wind: the air's velocity at the vehicle, from a steady part, discrete gusts and Dryden turbulence.

    spec = WindSpec(steady_ned_m_s=(3.0, 0.0, 0.0), gusts=(Gust((0.0, 4.0, 0.0), start_s=5.0, duration_s=2.0),),
                    turbulence="moderate")
    sim = Simulation(vehicle, wind=wind_model(spec, seed=0))

The field is uniform over the vehicle (the issue accepts it for turbulence: the XSF spans 0.5 m, against
turbulence scale lengths of 3 m and more): one air velocity, at the centre body, applied at every blade station
and body point.  ``WindSpec`` and ``Gust`` are plain data; ``WindModel`` evaluates them on simulation time only
(never the wall clock), the turbulence from a numpy Generator seeded from the run's seed.  Formulas, references
and choices: docs/model.md, "Wind and turbulence".

- **Steady**: a constant air velocity (NED, m/s).
- **Discrete gust** (``Gust``): the full 1-cosine pulse in time,
  v(t) = V_m / 2 (1 - cos(2 pi (t - t_0) / D)) for t_0 <= t <= t_0 + D, else 0:
  from 0 at t_0 to V_m at t_0 + D/2 and back to 0 at t_0 + D.  That is MIL-F-8785C's 1-cosine ramp
  (v = V_m / 2 (1 - cos(pi x / d_m)), also MIL-HDBK-1797's) of length d_m = D/2 up, followed by the same ramp
  down, written in time t instead of distance x because a hovering vehicle travels nowhere.  Gusts add up.
- **Dryden turbulence** (``DrydenTurbulence``): MIL-F-8785C low-altitude scale lengths and intensities from the
  altitude (``dryden_parameters``), spectra Phi_u = sigma_u^2 (2 L_u / pi) / (1 + (L_u Omega)^2) and
  Phi_v,w = sigma^2 (L / pi) (1 + 3 (L Omega)^2) / (1 + (L Omega)^2)^2, frozen in the air and carried past the
  vehicle at V = max(airspeed relative to the steady wind, W_20) (``reference_speed_m_s``), discretised exactly
  (the samples have the continuous process's covariance at the sample instants, whatever the interval).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np

FOOT_M = 0.3048
KNOT_M_S = 1852.0 / 3600.0
# W_20, the wind speed at 20 ft of each MIL-F-8785C low-altitude turbulence level (light, moderate, severe)
TURBULENCE_W20_M_S = {"none": 0.0, "light": 15.0 * KNOT_M_S, "moderate": 30.0 * KNOT_M_S, "severe": 45.0 * KNOT_M_S}
TURBULENCE_LEVELS = tuple(TURBULENCE_W20_M_S)
# the low-altitude model's range (MIL-F-8785C: below 1000 ft; its scale lengths vanish at the ground):
# the altitude is clamped to it
LOW_ALTITUDE_MIN_M = 10.0 * FOOT_M
LOW_ALTITUDE_MAX_M = 1000.0 * FOOT_M
# the turbulence's random stream: this child of the run seed's SeedSequence (the sensors use children 0..3)
TURBULENCE_STREAM = 100

_C = math.sqrt(0.5)  # correlation of the two normalised states of a second-order Dryden filter
_Y1, _Y2 = 0.5 * (1.0 - math.sqrt(3.0)), math.sqrt(1.5)  # its output from the normalised states (unit variance)


def _vector3(values: Sequence[float], name: str) -> tuple[float, float, float]:
    arr = np.asarray(values, dtype=float).reshape(-1)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be 3 finite numbers (north, east, down m/s), got {list(np.atleast_1d(values))}")
    return (float(arr[0]), float(arr[1]), float(arr[2]))


@dataclass(frozen=True)
class Gust:
    """A discrete 1-cosine gust: the air's velocity rises from 0 at ``start_s`` to ``amplitude_ned_m_s`` at
    ``start_s + duration_s / 2`` and falls back to 0 at ``start_s + duration_s`` (module docstring)."""

    amplitude_ned_m_s: tuple[float, float, float]
    start_s: float
    duration_s: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "amplitude_ned_m_s", _vector3(self.amplitude_ned_m_s, "a gust's amplitude"))
        if not (math.isfinite(self.start_s) and self.start_s >= 0.0):
            raise ValueError(f"a gust's start must be a finite time >= 0 s, got {self.start_s}")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0.0):
            raise ValueError(f"a gust's duration must be positive and finite, got {self.duration_s} s")

    def shape(self, time_s: float) -> float:
        """(1 - cos(2 pi (t - t_0) / D)) / 2 within the gust, 0 outside: the fraction of the amplitude at ``time_s``."""
        tau = time_s - self.start_s
        if not 0.0 <= tau <= self.duration_s:
            return 0.0
        return 0.5 * (1.0 - math.cos(2.0 * math.pi * tau / self.duration_s))


@dataclass(frozen=True)
class WindSpec:
    """The wind of a run, plain data: steady air velocity (NED, m/s), gusts, and a turbulence level
    (``TURBULENCE_LEVELS``: none, light, moderate, severe)."""

    steady_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gusts: tuple[Gust, ...] = ()
    turbulence: str = "none"

    def __post_init__(self) -> None:
        object.__setattr__(self, "steady_ned_m_s", _vector3(self.steady_ned_m_s, "the steady wind"))
        object.__setattr__(self, "gusts", tuple(self.gusts))
        if not all(isinstance(g, Gust) for g in self.gusts):
            raise ValueError("gusts must be Gust values")
        if self.turbulence not in TURBULENCE_W20_M_S:
            raise ValueError(f"unknown turbulence {self.turbulence!r}: choose one of {', '.join(TURBULENCE_LEVELS)}")

    @property
    def calm(self) -> bool:
        """No wind at all: no steady part, no gust of any amplitude, no turbulence."""
        return (not any(self.steady_ned_m_s) and not any(any(g.amplitude_ned_m_s) for g in self.gusts)
                and self.turbulence == "none")

    def text(self) -> str:
        """One line for a run's summary or recording, e.g. "wind 3, 0, 0 m/s NED, 1 gust, turbulence moderate"."""
        n, e, d = self.steady_ned_m_s
        parts = [f"wind {n:g}, {e:g}, {d:g} m/s NED"]
        if self.gusts:
            parts.append(f"{len(self.gusts)} gust{'s' if len(self.gusts) > 1 else ''}")
        parts.append(f"turbulence {self.turbulence}")
        return ", ".join(parts)


class DrydenParameters(NamedTuple):
    """MIL-F-8785C low-altitude intensities (m/s) and scale lengths (m) of the u, v, w turbulence components."""

    sigma_u_m_s: float
    sigma_v_m_s: float
    sigma_w_m_s: float
    length_u_m: float
    length_v_m: float
    length_w_m: float


def dryden_parameters(altitude_m: float, turbulence: str) -> DrydenParameters:
    """MIL-F-8785C (and MIL-HDBK-1797), low altitude, h in ft clamped to [10, 1000]:
    L_w = h, L_u = L_v = h / (0.177 + 0.000823 h)^1.2; sigma_w = 0.1 W_20,
    sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4."""
    h_ft = min(max(altitude_m, LOW_ALTITUDE_MIN_M), LOW_ALTITUDE_MAX_M) / FOOT_M
    k = 0.177 + 0.000823 * h_ft
    sigma_w = 0.1 * TURBULENCE_W20_M_S[turbulence]
    sigma_uv = sigma_w / k**0.4
    length_uv = h_ft / k**1.2 * FOOT_M
    return DrydenParameters(sigma_uv, sigma_uv, sigma_w, length_uv, length_uv, h_ft * FOOT_M)


def reference_speed_m_s(airspeed_m_s: float, turbulence: str) -> float:
    """The speed V at which the frozen turbulence passes the vehicle (temporal frequency omega = Omega V):
    its airspeed relative to the steady wind, but at least W_20, the wind at 20 ft that the level's intensities
    come with (MIL-F-8785C): a vehicle hovering in that turbulence still sees its eddies carried past."""
    return max(airspeed_m_s, TURBULENCE_W20_M_S[turbulence])


class DrydenTurbulence:
    """The three Dryden shaping filters driven by white noise, in normalised states (unit stationary variance).

    u: first order, z' = -z/T + sqrt(2/T) n, T = L_u / V: over an interval h, with r = h / T,
    z <- e^-r z + sqrt(1 - e^-2r) n.  v and w: H(s) = (1 + sqrt(3) T s) / (1 + T s)^2 (T = L / V), as
    x2' = -x2/T + n, x1' = -x1/T + x2, output (1 - sqrt 3) x1 / T^2 + sqrt 3 x2 / T, in the states
    z1 = 2 x1 / T^2, z2 = sqrt(2) x2 / T (with n of intensity T: stationary variance 1, correlation 1/sqrt 2, output
    y = (1 - sqrt 3)/2 z1 + sqrt(3/2) z2 of variance 1), whose exact transition is
    Phi = e^-r [[1, sqrt(2) r], [0, 1]] with noise covariance [[P(3, 2r), P(2, 2r)/sqrt 2], [P(2, 2r)/sqrt 2,
    P(1, 2r)]], P the regularised lower incomplete gamma function (``erlang_cdfs``).  The normalised
    states keep their distribution when T changes (altitude, airspeed), so the components are sigma z at every
    instant.  The first sample is drawn from the stationary distribution; each interval draws five normals.
    """

    def __init__(self, turbulence: str, rng: np.random.Generator) -> None:
        if turbulence not in TURBULENCE_W20_M_S:
            raise ValueError(f"unknown turbulence {turbulence!r}: choose one of {', '.join(TURBULENCE_LEVELS)}")
        self.turbulence = turbulence
        self._rng = rng
        self._z: list[float] | None = None  # z_u, z1_v, z2_v, z1_w, z2_w

    def sample(self, interval_s: float, speed_m_s: float, altitude_m: float) -> tuple[float, float, float]:
        """Advance the filters by ``interval_s`` (the first call: draw the stationary state) at reference speed
        ``speed_m_s`` (``reference_speed_m_s``) and ``altitude_m``; the (u, v, w) components in m/s."""
        p = dryden_parameters(altitude_m, self.turbulence)
        n = self._rng.standard_normal(5).tolist()
        z = self._z
        if z is None:
            z = self._z = [n[0], n[1], _C * (n[1] + n[2]), n[3], _C * (n[3] + n[4])]
        else:
            r = interval_s * speed_m_s / p.length_u_m
            z[0] = math.exp(-r) * z[0] + math.sqrt(-math.expm1(-2.0 * r)) * n[0]
            _second_order(z, 1, interval_s * speed_m_s / p.length_v_m, n[1], n[2])
            _second_order(z, 3, interval_s * speed_m_s / p.length_w_m, n[3], n[4])
        return (p.sigma_u_m_s * z[0], p.sigma_v_m_s * (_Y1 * z[1] + _Y2 * z[2]),
                p.sigma_w_m_s * (_Y1 * z[3] + _Y2 * z[4]))


def erlang_cdfs(x: float) -> tuple[float, float, float]:
    """P(1, x), P(2, x), P(3, x): the regularised lower incomplete gamma function at integer k,
    P(k, x) = 1 - e^-x sum_{j<k} x^j / j! = e^-x sum_{j>=k} x^j / j! (the series below x = 1: no cancellation)."""
    e = math.exp(-x)
    if x >= 1.0:
        return 1.0 - e, 1.0 - e * (1.0 + x), 1.0 - e * (1.0 + x + 0.5 * x * x)
    tail, term, j = 0.0, x * x * x / 6.0, 3  # sum_{j>=3} x^j / j!
    while term > 1e-17 * tail:
        tail += term
        j += 1
        term *= x / j
    return e * (tail + 0.5 * x * x + x), e * (tail + 0.5 * x * x), e * tail


def _second_order(z: list[float], i: int, r: float, n1: float, n2: float) -> None:
    """One exact step of a normalised second-order Dryden filter (states z[i], z[i + 1]) over r = h / T."""
    e = math.exp(-r)
    q22, q12, q11 = erlang_cdfs(2.0 * r)
    q12 *= _C
    l11 = math.sqrt(q11)
    l21 = q12 / l11 if l11 > 0.0 else 0.0
    l22 = math.sqrt(max(q22 - l21 * l21, 0.0))
    z1, z2 = z[i], z[i + 1]
    z[i] = e * (z1 + math.sqrt(2.0) * r * z2) + l11 * n1
    z[i + 1] = e * z2 + l21 * n1 + l22 * n2


class WindModel:
    """The air's velocity at the vehicle for a :class:`WindSpec`, stepped on simulation time only.

    ``air_velocity_ned(time_s, position_ned_m, velocity_ned_m_s)`` = steady + gusts at ``time_s`` + turbulence.
    The turbulence advances from the previous call's time to ``time_s`` (exactly, whatever the interval); a call
    at the same time again gives the same value; an earlier time is an error (a random process is not run
    backwards).  Its u axis is the steady wind's horizontal direction (north when it has none), v 90 degrees to the
    right of it, w down (MIL-F-8785C's low-altitude axes: along the mean wind, lateral, vertical); the altitude is
    -down of ``position_ned_m`` (the ground is z = 0), the airspeed |velocity - steady|.  ``seed``: the run's seed;
    the turbulence draws from child ``TURBULENCE_STREAM`` of its ``SeedSequence``.
    """

    def __init__(self, spec: WindSpec, seed: int = 0) -> None:
        self.spec = spec
        self._turbulence = None
        if spec.turbulence != "none":
            rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(TURBULENCE_STREAM,)))
            self._turbulence = DrydenTurbulence(spec.turbulence, rng)
        north, east, _ = spec.steady_ned_m_s
        heading = math.atan2(east, north) if north or east else 0.0
        self._u_axis = (math.cos(heading), math.sin(heading))  # v = (-sin, cos): 90 degrees right of u; w down
        self._time_s: float | None = None
        self._air = np.array(spec.steady_ned_m_s)

    def air_velocity_ned(self, time_s: float, position_ned_m: np.ndarray, velocity_ned_m_s: np.ndarray) -> np.ndarray:
        """The air's velocity (NED, m/s) at the vehicle at ``time_s``; see the class docstring."""
        last = self._time_s
        if last is not None and time_s <= last:
            if time_s < last:
                raise ValueError(f"the wind steps forward only: asked for t = {time_s} s after t = {last} s")
            return self._air.copy()
        steady = self.spec.steady_ned_m_s
        north, east, down = steady
        for gust in self.spec.gusts:
            fraction = gust.shape(time_s)
            if fraction:
                north += fraction * gust.amplitude_ned_m_s[0]
                east += fraction * gust.amplitude_ned_m_s[1]
                down += fraction * gust.amplitude_ned_m_s[2]
        if self._turbulence is not None:
            airspeed = math.dist(steady, (float(velocity_ned_m_s[0]), float(velocity_ned_m_s[1]),
                                          float(velocity_ned_m_s[2])))
            u, v, w = self._turbulence.sample(0.0 if last is None else time_s - last,
                                              reference_speed_m_s(airspeed, self._turbulence.turbulence),
                                              -float(position_ned_m[2]))
            c, s = self._u_axis
            north += c * u - s * v
            east += s * u + c * v
            down += w
        self._time_s = float(time_s)
        self._air = np.array((north, east, down))
        return self._air.copy()


def wind_model(spec: WindSpec | None, seed: int = 0) -> WindModel | None:
    """The model of ``spec``, or None when there is no wind (``spec`` None or calm): then nothing is computed."""
    if spec is None or spec.calm:
        return None
    return WindModel(spec, seed)
