"""Where the simulated vehicle is on the Earth: WGS-84 geodesy around a home point, and the ISA troposphere.

Local frame and geodetic coordinates
    The simulation's inertial frame is NED (north, east, down) with its origin at ``Home`` and its axes along the
    local geodetic north, east and ellipsoid normal.  A local offset is turned into latitude, longitude and height
    exactly, through Earth-centred Earth-fixed (ECEF) coordinates, not with a flat-Earth approximation
    (NIMA TR8350.2, "Department of Defense World Geodetic System 1984", 3rd ed., section 4):

        N(phi) = a / sqrt(1 - e^2 sin^2 phi)                                   prime-vertical radius of curvature
        x = (N + h) cos phi cos lam,   y = (N + h) cos phi sin lam,   z = (N (1 - e^2) + h) sin phi
        r_ecef = r_ecef(home) + R_ne(home) r_ned,   R_ne = [n e d] (the local axes in ECEF as columns)
            n = (-sin phi cos lam, -sin phi sin lam, cos phi)
            e = (-sin lam, cos lam, 0)
            d = (-cos phi cos lam, -cos phi sin lam, -sin phi)

    with a = 6378137 m and f = 1/298.257223563 (e^2 = f (2 - f)).  The way back, ECEF to geodetic, iterates the
    latitude (Bowring's fixed point, Hofmann-Wellenhof et al., "GNSS", 2008, section 10.2.1):

        lam = atan2(y, x),  p = sqrt(x^2 + y^2),  phi_0 = atan2(z, p (1 - e^2))
        phi_{k+1} = atan2(z + e^2 N(phi_k) sin phi_k, p),   h = p cos phi + z sin phi - a sqrt(1 - e^2 sin^2 phi)

    which contracts by a factor of about e^2 ~ 0.0067 per pass: the loop stops at machine precision within
    a few passes for any point near the surface.

    Heights are heights above the ellipsoid, and are also what the sensors report as altitude above mean sea level:
    the geoid undulation (about +45 m around Paris, EGM2008) is not modelled.  PX4 only uses differences of GPS and
    baro heights, and the ~7 ppm scale error this makes in the ECEF radius is 7 mm over a kilometre.

International Standard Atmosphere (troposphere, ICAO Doc 7488/3, US Standard Atmosphere 1976)
        T(H) = T0 - L H,   p(H) = p0 (1 - (L / T0) H)^(g0 M / (R* L)) = 101325 (1 - 2.25577e-5 H)^5.25588
        H(p) = (1 - (p / p0)^(1 / 5.25588)) / 2.25577e-5                            (pressure altitude)

    with T0 = 288.15 K, L = 0.0065 K/m, p0 = 101325 Pa, valid below the tropopause (H <= 11 km).  H is the
    geopotential altitude; it differs from the geometric altitude h by h^2 / R_E (0.16 m at 1 km), which is
    neglected: the sensors pass the geometric altitude.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)

ISA_SEA_LEVEL_PRESSURE_PA = 101325.0
ISA_SEA_LEVEL_TEMPERATURE_K = 288.15
ISA_LAPSE_RATE_K_M = 0.0065
_ISA_SCALE_1_M = 2.25577e-5  # L / T0
_ISA_EXPONENT = 5.25588  # g0 M / (R* L)
CELSIUS_OFFSET_K = 273.15


@dataclass(frozen=True)
class Home:
    """The origin of the NED frame: geodetic latitude and longitude (degrees, WGS-84) and height (metres)."""

    latitude_deg: float
    longitude_deg: float
    altitude_m: float


# The XSF's lab: IBISC, Universite d'Evry Val d'Essonne, 40 rue du Pelvoux, in the former commune of Courcouronnes
# (91080), now Evry-Courcouronnes.  Coordinates: Courcouronnes' reference point 48 deg 37' 02" N, 2 deg 24' 31" E
# (French Wikipedia infobox, from IGN); the lab's building is within the commune's 3 km square, so within about
# 2 km of it.  Height: Courcouronnes lies on a plateau between 77 and 96 m above sea level (same source): 85 m.
DEFAULT_HOME = Home(latitude_deg=48.617222, longitude_deg=2.408611, altitude_m=85.0)


def geodetic_to_ecef(latitude_deg: float, longitude_deg: float, altitude_m: float) -> np.ndarray:
    """ECEF position (m) of a geodetic point on WGS-84."""
    phi, lam = math.radians(latitude_deg), math.radians(longitude_deg)
    s, c = math.sin(phi), math.cos(phi)
    n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s * s)
    return np.array(
        [
            (n + altitude_m) * c * math.cos(lam),
            (n + altitude_m) * c * math.sin(lam),
            (n * (1.0 - WGS84_E2) + altitude_m) * s,
        ]
    )


def ecef_to_geodetic(ecef_m: Sequence[float]) -> tuple[float, float, float]:
    """(latitude deg, longitude deg, height m) of an ECEF position, to machine precision."""
    x, y, z = (float(v) for v in ecef_m)
    p = math.hypot(x, y)
    lam = math.atan2(y, x)
    phi = math.atan2(z, p * (1.0 - WGS84_E2))
    for _ in range(20):
        s = math.sin(phi)
        n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s * s)
        updated = math.atan2(z + WGS84_E2 * n * s, p)
        converged = abs(updated - phi) < 1e-15
        phi = updated
        if converged:
            break
    s, c = math.sin(phi), math.cos(phi)
    h = p * c + z * s - WGS84_A_M * math.sqrt(1.0 - WGS84_E2 * s * s)
    return math.degrees(phi), math.degrees(lam), h


def ned_to_ecef_rotation(home: Home) -> np.ndarray:
    """R_ne: NED components at ``home`` -> ECEF components (columns: north, east, down)."""
    phi, lam = math.radians(home.latitude_deg), math.radians(home.longitude_deg)
    sp, cp, sl, cl = math.sin(phi), math.cos(phi), math.sin(lam), math.cos(lam)
    return np.array(
        [
            [-sp * cl, -sl, -cp * cl],
            [-sp * sl, cl, -cp * sl],
            [cp, 0.0, -sp],
        ]
    )


@functools.lru_cache(maxsize=16)
def _home_frame(home: Home) -> tuple[np.ndarray, np.ndarray]:
    """Home's ECEF position and R_ne: computed once per home (the control loop converts points every cycle)."""
    return geodetic_to_ecef(home.latitude_deg, home.longitude_deg, home.altitude_m), ned_to_ecef_rotation(home)


def ned_to_geodetic(ned_m: Sequence[float], home: Home) -> tuple[float, float, float]:
    """(latitude deg, longitude deg, height m) of the point at NED offset ``ned_m`` from ``home``."""
    origin, rotation = _home_frame(home)
    return ecef_to_geodetic(origin + rotation @ np.asarray(ned_m, dtype=float))


def geodetic_to_ned(latitude_deg: float, longitude_deg: float, altitude_m: float, home: Home) -> np.ndarray:
    """NED offset (m) from ``home`` of a geodetic point: the inverse of :func:`ned_to_geodetic`."""
    origin, rotation = _home_frame(home)
    return rotation.T @ (geodetic_to_ecef(latitude_deg, longitude_deg, altitude_m) - origin)


def isa_temperature_k(altitude_m: float) -> float:
    """ISA air temperature (K) at a (geopotential) altitude in the troposphere."""
    return ISA_SEA_LEVEL_TEMPERATURE_K - ISA_LAPSE_RATE_K_M * altitude_m


def isa_pressure_pa(altitude_m: float) -> float:
    """ISA static pressure (Pa) at a (geopotential) altitude in the troposphere."""
    return ISA_SEA_LEVEL_PRESSURE_PA * (1.0 - _ISA_SCALE_1_M * altitude_m) ** _ISA_EXPONENT


def isa_pressure_altitude_m(pressure_pa: float) -> float:
    """Pressure altitude (m): the ISA altitude at which the static pressure is ``pressure_pa``."""
    return (1.0 - (pressure_pa / ISA_SEA_LEVEL_PRESSURE_PA) ** (1.0 / _ISA_EXPONENT)) / _ISA_SCALE_1_M
