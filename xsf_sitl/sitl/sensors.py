"""Flight-controller sensors derived from the true state: IMU, barometer, magnetometer and GPS, in SI units.

    suite = SensorSuite(vehicle, seed=1)
    imu = suite.imu(state, dt=0.004)          # every step
    baro, mag = suite.baro(state), suite.mag(state)
    fix = suite.gps(state)                     # every step; None until a new fix is due
    suite.geodetic(state), suite.true_specific_force(state)   # ground truth, no errors

The MAVLink endpoint converts these to its messages' units; nothing here knows about MAVLink.  The error model of
each sensor comes from the vehicle file's ``[sensors]`` table (``vehicle.Sensors``).

IMU (on the rigid central body, at r = ``vehicle.imu.position_m``, body FRD)
    The point's inertial acceleration is that of the body origin O plus the rigid-body terms (e.g. Greenwood,
    "Principles of Dynamics", 2nd ed., eq. 7-13), and an accelerometer measures specific force, the acceleration
    less gravity, in its own axes (Titterton & Weston, "Strapdown Inertial Navigation Technology", 2nd ed., 3.2):

        a_imu = a_O + A (alpha x r + omega x (omega x r))
        f     = A^T (a_imu - g_ned),   g_ned = (0, 0, 9.80665) m/s^2,   gyro = omega

    with A the body-to-NED rotation, a_O = ``state.acceleration_ned_m_s2``, omega and alpha the body rates and
    angular accelerations.  At rest and level f = (0, 0, -9.80665).  The vibration of the flexible arms and blades
    is in a_O, omega and alpha already: none is added here.  Errors (IEEE Std 952-1997 angle/velocity random walk
    and rate random walk; discrete form as in the Kalibr "IMU Noise Model", Furgale et al.):

        b_k = b_{k-1} + sigma_rw sqrt(dt) N(0, 1),   b_0 = sigma_turn_on N(0, 1)
        y_k = clip(y_true + b_k + (sigma_density / sqrt(dt)) N(0, 1), -range, +range)

    per axis, independently; ``noise=False`` gives the truth (still clipped at the range).

Barometer (on the same board as the IMU)
    ISA (``geodesy``) at the board's altitude h = home.altitude_m - (p_ned + A r)_down; the Earth's curvature is
    neglected here (it lowers the surface by d^2 / 2R: 7 mm at 300 m).  Pressure noise sigma_p N(0, 1) on a bias
    that random-walks in time (sigma_rw sqrt(t_k - t_{k-1}) N(0, 1)); the pressure altitude is that of the noisy
    pressure; temperature T(h) plus sigma_T N(0, 1).

Magnetometer
    The WMM-2025 main field (Chulliat et al., "The US/UK World Magnetic Model for 2025-2030", NOAA NCEI / BGS,
    2025; via pygeomag) at home and ``epoch_year``, once (it changes by a few nT over the vehicle's range), in
    NED; measured as A^T B_ned + sigma N(0, 1) per axis.

GPS
    A fix every 1 / rate_hz seconds of simulated time (first at the first call), reporting the truth of
    ``delay_s`` earlier: the latest state passed at or before t - delay (so call :meth:`SensorSuite.gps` at every
    step, and the delay is exact to one step).  The position error is a first-order Gauss-Markov process (Brown &
    Hwang, "Introduction to Random Signals and Applied Kalman Filtering", 4th ed., 2.9) plus white noise:

        e_k = exp(-dt/tau) e_{k-1} + sigma sqrt(1 - exp(-2 dt/tau)) N(0, 1),   e_0 = sigma N(0, 1) (stationary)
        p_reported = p_true + e_k + sigma_white N(0, 1),   v_reported = v_true + sigma_v N(0, 1)

    with sigma = (horizontal, horizontal, vertical) in NED.  Latitude, longitude and height come from the NED
    position through WGS-84 (``geodesy.ned_to_geodetic``).  Course over ground is that of the reported velocity,
    in [0, 2 pi), or None below 0.5 m/s of ground speed.

Determinism: one generator from ``seed`` and an independent child stream per sensor (``Generator.spawn``), each
sensor drawing a fixed number of variates per call, so the same seed and the same calls give identical outputs and
one sensor's calls do not change another's noise.
"""

from __future__ import annotations

import datetime
import math
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from pygeomag import GeoMag, decimal_year_from_date

from ..wire.rotation import Matrix3, Vector3, body_to_ned, clip, cross3, dot3, ned_to_body, rotation_matrix
from ..wire.geodesy import (
    CELSIUS_OFFSET_K,
    DEFAULT_HOME,
    Home,
    isa_pressure_altitude_m,
    isa_pressure_pa,
    isa_temperature_k,
    ecef_to_geodetic,
    geodetic_to_ecef,
    ned_to_ecef_rotation,
)
from ..vehicle import GRAVITY_M_S2, Vehicle

if TYPE_CHECKING:
    from ..dynamics.simulation import State

DEFAULT_EPOCH_YEAR = 2026.95  # a fixed date inside WMM-2025's life span (2025.0-2030.0), for reproducible runs
COURSE_MIN_SPEED_M_S = 0.5  # below this ground speed a receiver's course over ground is meaningless
GPS_FIX_3D = 3
_TIME_EPS_S = 1e-9  # simulated times are sums of float steps: compare them with this slack


@dataclass(frozen=True)
class ImuSample:
    """Specific force (m/s^2) and angular rate (rad/s) in body FRD; the ISA air temperature at the board (deg C)."""

    accel_frd_m_s2: np.ndarray
    gyro_frd_rad_s: np.ndarray
    temperature_c: float


@dataclass(frozen=True)
class BaroSample:
    """Static pressure (Pa), the ISA pressure altitude of that pressure (m), air temperature (deg C)."""

    pressure_pa: float
    pressure_altitude_m: float
    temperature_c: float


@dataclass(frozen=True)
class MagSample:
    """Magnetic field (T) in body FRD."""

    field_frd_tesla: np.ndarray


@dataclass(frozen=True)
class GpsSample:
    """One fix, reported at ``time_s`` (simulated), describing the vehicle ``delay_s`` earlier.

    Altitude is metres above mean sea level (taken as the ellipsoid, see ``geodesy``); eph and epv are the
    receiver's own horizontal and vertical accuracy estimates (m); ``fix_type`` 3 is a 3D fix.
    """

    time_s: float
    latitude_deg: float
    longitude_deg: float
    altitude_m: float
    velocity_ned_m_s: np.ndarray
    ground_speed_m_s: float
    course_over_ground_rad: float | None
    eph_m: float
    epv_m: float
    satellites_visible: int
    fix_type: int


class SensorSuite:
    """The sensors of one vehicle at one home; each method takes a :class:`State` and returns one sample.

    ``seed`` fixes every noise stream; ``noise=False`` returns the truth (no bias, no noise, no drift: only the
    IMU's range clipping remains), whose baro and mag values repeat exactly at rest: PX4 declares such a sensor
    STALE after 100 equal values and denies arming.  ``epoch_year`` is the decimal year of the magnetic field
    (None: today, UTC; pygeomag refuses dates outside WMM-2025's 2025.0-2030.0).
    """

    def __init__(
        self,
        vehicle: Vehicle,
        home: Home = DEFAULT_HOME,
        seed: int = 0,
        noise: bool = True,
        epoch_year: float | None = DEFAULT_EPOCH_YEAR,
    ) -> None:
        self.vehicle = vehicle
        self.home = home
        self.noise = noise
        self.config = vehicle.sensors
        if epoch_year is None:
            epoch_year = decimal_year_from_date(datetime.datetime.now(datetime.UTC))
        self.epoch_year = float(epoch_year)
        self._imu_rng, self._baro_rng, self._mag_rng, self._gps_rng = np.random.default_rng(seed).spawn(4)
        self._imu_position_m: Vector3 = tuple(float(v) for v in vehicle.imu.position_m)  # type: ignore[assignment]
        self._home_ecef_m = geodetic_to_ecef(home.latitude_deg, home.longitude_deg, home.altitude_m)
        self._ned_to_ecef = ned_to_ecef_rotation(home)
        self._truth_state: State | None = None  # the state of the last true_specific_force, and its result
        self._truth_frd_m_s2: Vector3 = (0.0, 0.0, 0.0)
        self._rotation_state: State | None = None  # the state of the last _rotation, and its result
        self._rotation_of_state: Matrix3 = rotation_matrix((1.0, 0.0, 0.0, 0.0))

        cfg = self.config
        turn_on = self._imu_rng.standard_normal(6)
        self._accel_bias = tuple((cfg.accel_turn_on_bias_m_s2 * turn_on[0:3] if noise else np.zeros(3)).tolist())
        self._gyro_bias = tuple((cfg.gyro_turn_on_bias_rad_s * turn_on[3:6] if noise else np.zeros(3)).tolist())

        field = GeoMag(coefficients_file="wmm/WMM_2025.COF").calculate(
            glat=home.latitude_deg, glon=home.longitude_deg, alt=home.altitude_m / 1000.0, time=self.epoch_year
        )
        self.earth_field_ned_tesla = np.array([field.x, field.y, field.z]) * 1e-9  # WMM gives nT
        self._earth_field: Vector3 = tuple(self.earth_field_ned_tesla.tolist())  # type: ignore[assignment]

        self._baro_bias_pa = 0.0
        self._baro_time_s: float | None = None

        self._gps_history: deque[tuple[float, np.ndarray, np.ndarray]] = deque()
        self._gps_start_s: float | None = None
        self._gps_fixes = 0  # fixes reported so far: the next is due at start + fixes / rate
        self._gps_last_fix_s = 0.0
        self._gps_error_m = np.zeros(3)
        horizontal, vertical = cfg.gps_horizontal_noise_m, cfg.gps_vertical_noise_m
        self._gps_sigma_m = np.array([horizontal, horizontal, vertical])

    # ------------------------------------------------------------------ truth
    def _geodetic_of(self, ned_m) -> tuple[float, float, float]:
        """``geodesy.ned_to_geodetic(ned_m, self.home)``, with home's ECEF position and axes computed once."""
        return ecef_to_geodetic(self._home_ecef_m + self._ned_to_ecef @ np.asarray(ned_m, dtype=float))

    def geodetic(self, state: State) -> tuple[float, float, float]:
        """True (latitude deg, longitude deg, altitude m) of the body origin: no noise, no delay."""
        return self._geodetic_of(state.position_ned_m)

    def true_specific_force(self, state: State) -> np.ndarray:
        """Specific force (m/s^2, body FRD) at the IMU's position: what a perfect, unlimited accelerometer reads.

        Computed once per state (the IMU and the ground truth of the same exchange ask for it); a new array each
        call."""
        return np.array(self._specific_force(state))

    def _rotation(self, state: State) -> Matrix3:
        """The body-to-NED rotation matrix of ``state`` (rows as tuples), cached for the last state."""
        if state is not self._rotation_state:
            self._rotation_of_state = rotation_matrix(state.attitude_wxyz.tolist())
            self._rotation_state = state
        return self._rotation_of_state

    def _specific_force(self, state: State) -> Vector3:
        """:meth:`true_specific_force` as floats, cached for the last state."""
        if state is not self._truth_state:
            rot = self._rotation(state)
            omega = state.angular_velocity_frd_rad_s.tolist()
            r = self._imu_position_m
            a = cross3(state.angular_acceleration_frd_rad_s2.tolist(), r)
            b = cross3(omega, cross3(omega, r))
            rx, ry, rz = body_to_ned(rot, (a[0] + b[0], a[1] + b[1], a[2] + b[2]))
            ax, ay, az = state.acceleration_ned_m_s2.tolist()
            self._truth_frd_m_s2 = ned_to_body(rot, (ax + rx, ay + ry, az + rz - GRAVITY_M_S2))
            self._truth_state = state
        return self._truth_frd_m_s2

    def _board_altitude_m(self, state: State) -> float:
        down = self._rotation(state)[2]  # the last row of R: the down component of R r
        return self.home.altitude_m - (float(state.position_ned_m[2]) + dot3(down, self._imu_position_m))

    # ------------------------------------------------------------------ sensors
    def imu(self, state: State, dt: float) -> ImuSample:
        """Accelerometer and gyro at the IMU's position; ``dt`` is the sample interval (s) of the noise model."""
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ValueError(f"dt must be positive, got {dt!r}")
        cfg = self.config
        accel = self._specific_force(state)
        gyro = state.angular_velocity_frd_rad_s.tolist()
        if self.noise:
            z = self._imu_rng.standard_normal(12).tolist()
            root_dt = math.sqrt(dt)
            walk_a = cfg.accel_bias_random_walk_m_s3_rthz * root_dt
            walk_g = cfg.gyro_bias_random_walk_rad_s2_rthz * root_dt
            white_a = cfg.accel_noise_density_m_s2_rthz / root_dt
            white_g = cfg.gyro_noise_density_rad_s_rthz / root_dt
            self._accel_bias = tuple(b + walk_a * z[i] for i, b in enumerate(self._accel_bias))
            self._gyro_bias = tuple(b + walk_g * z[3 + i] for i, b in enumerate(self._gyro_bias))
            accel = [accel[i] + self._accel_bias[i] + white_a * z[6 + i] for i in range(3)]
            gyro = [gyro[i] + self._gyro_bias[i] + white_g * z[9 + i] for i in range(3)]
        a_range, g_range = cfg.accel_range_m_s2, cfg.gyro_range_rad_s
        temperature = isa_temperature_k(self._board_altitude_m(state)) - CELSIUS_OFFSET_K
        return ImuSample(accel_frd_m_s2=np.array([clip(v, -a_range, a_range) for v in accel]),
                         gyro_frd_rad_s=np.array([clip(v, -g_range, g_range) for v in gyro]), temperature_c=temperature)

    def baro(self, state: State) -> BaroSample:
        """Static pressure and temperature of the ISA at the board's altitude, with noise and drift."""
        cfg = self.config
        altitude = self._board_altitude_m(state)
        pressure = isa_pressure_pa(altitude)
        temperature = isa_temperature_k(altitude)
        if self.noise:
            z = self._baro_rng.standard_normal(3)
            if self._baro_time_s is not None and state.time_s > self._baro_time_s:
                elapsed = state.time_s - self._baro_time_s
                self._baro_bias_pa += cfg.baro_bias_random_walk_pa_s_rthz * math.sqrt(elapsed) * float(z[0])
            self._baro_time_s = state.time_s
            pressure += self._baro_bias_pa + cfg.baro_noise_pa * float(z[1])
            temperature += cfg.baro_temperature_noise_k * float(z[2])
        return BaroSample(
            pressure_pa=pressure,
            pressure_altitude_m=isa_pressure_altitude_m(pressure),
            temperature_c=temperature - CELSIUS_OFFSET_K,
        )

    def mag(self, state: State) -> MagSample:
        """The Earth's field at home in body axes, with white noise."""
        field = ned_to_body(self._rotation(state), self._earth_field)
        if self.noise:
            sigma, z = self.config.mag_noise_tesla, self._mag_rng.standard_normal(3).tolist()
            field = (field[0] + sigma * z[0], field[1] + sigma * z[1], field[2] + sigma * z[2])
        return MagSample(field_frd_tesla=np.array(field))

    def gps(self, state: State) -> GpsSample | None:
        """Record the state; return a fix when one is due (every 1 / rate_hz s), else None.  Call every step."""
        cfg = self.config
        t = state.time_s
        history = self._gps_history
        history.append((t, np.array(state.position_ned_m, float), np.array(state.velocity_ned_m_s, float)))
        target = t - cfg.gps_delay_s
        while len(history) > 1 and history[1][0] <= target + _TIME_EPS_S:
            history.popleft()  # history[0] is now the latest state at or before t - delay (or the first one)
        if self._gps_start_s is None:
            self._gps_start_s = t
        if t < self._gps_start_s + self._gps_fixes / cfg.gps_rate_hz - _TIME_EPS_S:
            return None
        self._gps_fixes = math.floor((t - self._gps_start_s) * cfg.gps_rate_hz + _TIME_EPS_S) + 1
        _, position, velocity = history[0]

        if self.noise:
            z = self._gps_rng.standard_normal(9)
            if self._gps_fixes == 1:
                self._gps_error_m = self._gps_sigma_m * z[0:3]
            else:
                decay = math.exp(-(t - self._gps_last_fix_s) / cfg.gps_noise_correlation_time_s)
                self._gps_error_m = decay * self._gps_error_m + self._gps_sigma_m * math.sqrt(1.0 - decay**2) * z[0:3]
            position = position + self._gps_error_m + cfg.gps_white_noise_m * z[3:6]
            velocity = velocity + cfg.gps_velocity_noise_m_s * z[6:9]
        self._gps_last_fix_s = t

        latitude, longitude, altitude = self._geodetic_of(position)
        speed = math.hypot(velocity[0], velocity[1])
        course = None
        if speed >= COURSE_MIN_SPEED_M_S:
            course = math.atan2(velocity[1], velocity[0]) % (2.0 * math.pi)
            course = 0.0 if course >= 2.0 * math.pi else course  # -1e-17 % 2 pi rounds to 2 pi
        return GpsSample(
            time_s=t,
            latitude_deg=latitude,
            longitude_deg=longitude,
            altitude_m=altitude,
            velocity_ned_m_s=velocity,
            ground_speed_m_s=speed,
            course_over_ground_rad=course,
            eph_m=cfg.gps_eph_m,
            epv_m=cfg.gps_epv_m,
            satellites_visible=cfg.gps_satellites,
            fix_type=GPS_FIX_3D,
        )
