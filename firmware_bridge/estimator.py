"""State estimation of the built-in firmware from HIL_SENSOR and HIL_GPS (or ground truth for comparison).

- Attitude: complementary filter on the quaternion (Mahony et al. 2008): the gyro is integrated; the
  accelerometer, compared with the specific force expected from the estimated acceleration (the XSF accelerates
  level on its swivels: the accelerometer is not a gravity sensor then), and the magnetometer's horizontal field
  (against the World Magnetic Model at the first GPS fix) pull the estimate; a slow integral estimates the gyro
  bias.
- Position and velocity (NED from home): predicted with the accelerometer rotated to NED plus gravity; corrected
  by GPS position and velocity compared with the estimate of ``EST_GPS_DELAY`` ago (the receiver's latency; the
  correction is applied now), and the barometric altitude relative to the first second's mean.  Height follows the baro
  (PX4's EKF2_HGT_REF baro): GPS height, whose error wanders by tenths of metres over a minute, only pulls it
  with a time constant of about 50 s.
- Home is the first GPS fix, where the vehicle stands, so heights are relative to the take-off point.
All in SI inside: the MAVLink units are converted in ``read_*`` below, the only place that sees them.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from xsf_sitl.wire.geodesy import Home, geodetic_to_ned, isa_pressure_altitude_m
from xsf_sitl.wire.hil import FIELDS_BARO, FIELDS_MAG, HPA_TO_PA
from xsf_sitl.wire.rotation import cross3, rotation_matrix
from xsf_sitl.vehicle import GRAVITY_M_S2

from .commander import Estimate

GPS_DELAY_S = 0.11  # receiver latency assumed by the estimator (the simulated u-blox's)
GPS_TIMEOUT_S = 0.5
K_ACC = 1.0  # attitude correction gains [rad/s per unit error]
K_MAG = 0.5
K_BIAS = 0.02
K_POS, K_VEL = 0.25, 0.35  # GPS correction per fix (10 Hz)
K_BARO = 0.02  # per baro sample (50 Hz)
BARO_ZERO_SAMPLES = 50  # the baro's reference height: the mean of its first second (one sample is 0.1 m off)
K_GPS_HEIGHT = 0.002  # per fix: height is the baro's (as PX4's EKF2_HGT_REF), GPS only bounds its drift (~50 s)
ACC_FILTER_S = 0.2  # low-pass time constant of the acceleration estimate


@dataclass(frozen=True)
class ImuReading:
    accel_frd: np.ndarray
    gyro_frd: np.ndarray
    mag_frd_gauss: np.ndarray | None
    pressure_altitude_m: float | None


def read_sensor(msg) -> ImuReading:
    """HIL_SENSOR -> SI (magnetometer kept in gauss: only its direction is used)."""
    mag = np.array([msg.xmag, msg.ymag, msg.zmag]) if msg.fields_updated & FIELDS_MAG == FIELDS_MAG else None
    baro = None
    if msg.fields_updated & FIELDS_BARO == FIELDS_BARO:
        baro = isa_pressure_altitude_m(msg.abs_pressure * HPA_TO_PA)
    return ImuReading(np.array([msg.xacc, msg.yacc, msg.zacc]), np.array([msg.xgyro, msg.ygyro, msg.zgyro]), mag, baro)


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ])


class StateEstimator:
    """Feeds on HIL frames; ``estimate`` is ready once the first GPS fix has set home."""

    def __init__(self) -> None:
        self.q = np.array([1.0, 0.0, 0.0, 0.0])
        self.gyro_bias = np.zeros(3)
        self.position = np.zeros(3)
        self.velocity = np.zeros(3)
        self.rates = np.zeros(3)
        self.home: Home | None = None
        self._baro0: float | None = None
        self._baro_samples = 0
        self._mag_ref: np.ndarray | None = None
        self._last_gps: float = -1e9
        self._history: deque = deque(maxlen=64)
        self._time = 0.0
        self._aligned = False
        self._acc_ned = np.zeros(3)

    @property
    def ready(self) -> bool:
        return self.home is not None and self._aligned

    def update(self, time_s: float, reading: ImuReading, gps=None) -> None:
        dt = min(max(time_s - self._time, 0.0), 0.05) if self._time else 0.0
        self._time = time_s
        if not self._aligned:
            self._align(reading)
        self._attitude(reading, dt)
        self._predict(reading, dt)
        if reading.pressure_altitude_m is not None:
            if self._baro_samples < BARO_ZERO_SAMPLES:  # the reference: the mean of the first samples
                self._baro_samples += 1
                previous = self._baro0 if self._baro0 is not None else 0.0
                self._baro0 = previous + (reading.pressure_altitude_m - previous) / self._baro_samples
            baro_z = -(reading.pressure_altitude_m - self._baro0)
            self.position[2] += K_BARO * (baro_z - self.position[2])
        if gps is not None:
            self._gps(time_s, gps)
        self._update_acceleration(dt)
        self._history.append((time_s, self.position.copy(), self.velocity.copy()))

    def _align(self, reading: ImuReading) -> None:
        """Level from the accelerometer at start (the vehicle is at rest); yaw from the magnetometer later."""
        f = reading.accel_frd
        if np.linalg.norm(f) < 1.0:
            return
        roll = math.atan2(-f[1], -f[2])
        pitch = math.atan2(f[0], math.hypot(f[1], f[2]))
        cr, sr, cp, sp = math.cos(roll / 2), math.sin(roll / 2), math.cos(pitch / 2), math.sin(pitch / 2)
        self.q = np.array([cr * cp, sr * cp, cr * sp, -sr * sp])
        self._aligned = True

    def _attitude(self, reading: ImuReading, dt: float) -> None:
        rot = rotation_matrix(self.q)
        correction = np.zeros(3)
        f = reading.accel_frd
        norm = np.linalg.norm(f)
        # expected specific force: the estimated acceleration minus gravity, in body axes (the XSF accelerates
        # level on its swivels, so the accelerometer is not a gravity sensor while it does)
        expected = rot.T @ (self._acc_ned - np.array([0.0, 0.0, GRAVITY_M_S2]))
        if norm > 0.5 * GRAVITY_M_S2:
            correction += K_ACC * cross3(f / norm, expected / np.linalg.norm(expected))
        if reading.mag_frd_gauss is not None and self._mag_ref is not None:
            m_ned = rot @ reading.mag_frd_gauss
            m_h = np.array([m_ned[0], m_ned[1], 0.0])
            r_h = np.array([self._mag_ref[0], self._mag_ref[1], 0.0])
            if np.linalg.norm(m_h) > 1e-6:
                yaw_error = math.atan2(cross3(m_h, r_h)[2], float(m_h @ r_h))  # from measured to reference
                correction += K_MAG * yaw_error * (rot.T @ np.array([0.0, 0.0, 1.0]))  # about NED down, body axes
        self.gyro_bias -= K_BIAS * correction * dt
        self.rates = reading.gyro_frd - self.gyro_bias
        omega = self.rates + correction
        angle = np.linalg.norm(omega) * dt
        if angle > 0:
            axis = omega / np.linalg.norm(omega)
            dq = np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])
            self.q = _quat_mul(self.q, dq)
            self.q /= np.linalg.norm(self.q)

    def _predict(self, reading: ImuReading, dt: float) -> None:
        acc = rotation_matrix(self.q) @ reading.accel_frd + np.array([0.0, 0.0, GRAVITY_M_S2])
        self.position += self.velocity * dt + 0.5 * acc * dt * dt
        self.velocity += acc * dt

    def _update_acceleration(self, dt: float) -> None:
        """The acceleration estimate that the attitude filter expects the accelerometer to feel: the *corrected*
        velocity estimate differentiated (GPS corrections included), low-passed (``ACC_FILTER_S``).

        The GPS corrections must be in it: the predicted part alone is R_est f + g, which holds the attitude
        error itself, so the accelerometer correction would cancel and the attitude drift on the gyro alone
        (found as 5-10 deg roll and yaw errors after a minute that kept the vehicle from landing, issue #4)."""
        if dt <= 0.0 or not self._history:
            return
        blend = dt / (ACC_FILTER_S + dt)
        self._acc_ned += blend * ((self.velocity - self._history[-1][2]) / dt - self._acc_ned)

    def _gps(self, time_s: float, gps) -> None:
        lat, lon, alt = gps.lat * 1e-7, gps.lon * 1e-7, gps.alt * 1e-3
        vel = np.array([gps.vn, gps.ve, gps.vd]) * 1e-2
        if gps.fix_type < 3:
            return
        self._last_gps = time_s
        if self.home is None:
            self.home = Home(lat, lon, alt)  # where the vehicle stands at the first fix: heights relative to it
            self._set_mag_reference(lat, lon, alt)
            self.position[:2] = 0.0
            return
        measured = geodetic_to_ned(lat, lon, alt, self.home)
        past_p, past_v = self._state_at(time_s - GPS_DELAY_S)
        self.position[:2] += K_POS * (measured[:2] - past_p[:2])
        self.position[2] += K_GPS_HEIGHT * (measured[2] - past_p[2])
        self.velocity += K_VEL * (vel - past_v)

    def _set_mag_reference(self, lat: float, lon: float, alt: float) -> None:
        from pygeomag import GeoMag

        result = GeoMag().calculate(glat=lat, glon=lon, alt=alt / 1000.0, time=2026.95)
        self._mag_ref = np.array([result.x, result.y, result.z])

    def _state_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        for stamp, p, v in reversed(self._history):
            if stamp <= t:
                return p, v
        return self.position, self.velocity

    def estimate(self) -> Estimate:
        return Estimate(
            time_s=self._time,
            position_ned=self.position.copy(),
            velocity_ned=self.velocity.copy(),
            attitude_wxyz=self.q.copy(),
            rates_frd=self.rates.copy(),
            position_valid=self.ready,
            gps_ok=self._time - self._last_gps < GPS_TIMEOUT_S,
        )


def ground_truth(msg, home: Home, time_s: float) -> Estimate:
    """Estimate from HIL_STATE_QUATERNION (the simulator's truth), for flying without estimation errors."""
    pos = geodetic_to_ned(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3, home)
    return Estimate(
        time_s=time_s,
        position_ned=pos,
        velocity_ned=np.array([msg.vx, msg.vy, msg.vz]) * 1e-2,
        attitude_wxyz=np.array(msg.attitude_quaternion, dtype=float),
        rates_frd=np.array([msg.rollspeed, msg.pitchspeed, msg.yawspeed]),
    )
