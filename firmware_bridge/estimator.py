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
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from xsf_sitl.wire.geodesy import Home, geodetic_to_ned, isa_pressure_altitude_m
from xsf_sitl.wire.hil import FIELDS_BARO, FIELDS_MAG, HPA_TO_PA
from xsf_sitl.wire.rotation import Vector3, body_to_ned, cross3, ned_to_body, norm3, rotation_matrix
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

Quaternion = tuple[float, float, float, float]


@dataclass(frozen=True)
class ImuReading:
    accel_frd: Vector3
    gyro_frd: Vector3
    mag_frd_gauss: Vector3 | None
    pressure_altitude_m: float | None


def read_sensor(msg) -> ImuReading:
    """HIL_SENSOR -> SI (magnetometer kept in gauss: only its direction is used)."""
    mag = (msg.xmag, msg.ymag, msg.zmag) if msg.fields_updated & FIELDS_MAG == FIELDS_MAG else None
    baro = None
    if msg.fields_updated & FIELDS_BARO == FIELDS_BARO:
        baro = isa_pressure_altitude_m(msg.abs_pressure * HPA_TO_PA)
    return ImuReading((msg.xacc, msg.yacc, msg.zacc), (msg.xgyro, msg.ygyro, msg.zgyro), mag, baro)


def _quat_mul(a: Sequence[float], b: Sequence[float]) -> Quaternion:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return (
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    )


class StateEstimator:
    """Feeds on HIL frames; ``estimate`` is ready once the first GPS fix has set home.

    Its state is plain floats (``q`` a 4-tuple, ``position`` and ``velocity`` lists, the rest 3-tuples): it is
    updated 250 times a second, a few operations on each component."""

    def __init__(self) -> None:
        self.q: Quaternion = (1.0, 0.0, 0.0, 0.0)
        self.gyro_bias: Vector3 = (0.0, 0.0, 0.0)
        self.position = [0.0, 0.0, 0.0]
        self.velocity = [0.0, 0.0, 0.0]
        self.rates: Vector3 = (0.0, 0.0, 0.0)
        self.home: Home | None = None
        self._baro0: float | None = None
        self._baro_samples = 0
        self._mag_ref: Vector3 | None = None
        self._last_gps: float = -1e9
        self._history: deque[tuple[float, Vector3, Vector3]] = deque(maxlen=64)
        self._time = 0.0
        self._aligned = False
        self._acc_ned: Vector3 = (0.0, 0.0, 0.0)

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
        self._history.append((time_s, tuple(self.position), tuple(self.velocity)))

    def _align(self, reading: ImuReading) -> None:
        """Level from the accelerometer at start (the vehicle is at rest); yaw from the magnetometer later."""
        f = reading.accel_frd
        if norm3(f) < 1.0:
            return
        roll = math.atan2(-f[1], -f[2])
        pitch = math.atan2(f[0], math.hypot(f[1], f[2]))
        cr, sr, cp, sp = math.cos(roll / 2), math.sin(roll / 2), math.cos(pitch / 2), math.sin(pitch / 2)
        self.q = (cr * cp, sr * cp, cr * sp, -sr * sp)
        self._aligned = True

    def _attitude(self, reading: ImuReading, dt: float) -> None:
        rot = rotation_matrix(self.q)
        cx = cy = cz = 0.0  # the correction, body axes
        f = reading.accel_frd
        norm = norm3(f)
        # expected specific force: the estimated acceleration minus gravity, in body axes (the XSF accelerates
        # level on its swivels, so the accelerometer is not a gravity sensor while it does)
        ax, ay, az = self._acc_ned
        expected = ned_to_body(rot, (ax, ay, az - GRAVITY_M_S2))
        if norm > 0.5 * GRAVITY_M_S2:
            size = norm3(expected)
            ex, ey, ez = cross3((f[0] / norm, f[1] / norm, f[2] / norm),
                                (expected[0] / size, expected[1] / size, expected[2] / size))
            cx, cy, cz = K_ACC * ex, K_ACC * ey, K_ACC * ez
        if reading.mag_frd_gauss is not None and self._mag_ref is not None:
            mx, my, _ = body_to_ned(rot, reading.mag_frd_gauss)
            rx, ry = self._mag_ref[0], self._mag_ref[1]
            if math.sqrt(mx * mx + my * my) > 1e-6:
                yaw_error = math.atan2(mx * ry - my * rx, mx * rx + my * ry)  # from measured to reference
                gain = K_MAG * yaw_error  # about NED down, in body axes: R^T (0, 0, 1), the last row of R
                down = rot[2]
                cx, cy, cz = cx + gain * down[0], cy + gain * down[1], cz + gain * down[2]
        bx, by, bz = self.gyro_bias
        bx, by, bz = bx - K_BIAS * cx * dt, by - K_BIAS * cy * dt, bz - K_BIAS * cz * dt
        self.gyro_bias = (bx, by, bz)
        gx, gy, gz = reading.gyro_frd
        self.rates = (gx - bx, gy - by, gz - bz)
        omega = (gx - bx + cx, gy - by + cy, gz - bz + cz)
        rate = norm3(omega)
        angle = rate * dt
        if angle > 0:
            s = math.sin(angle / 2)
            q = _quat_mul(self.q, (math.cos(angle / 2), s * (omega[0] / rate), s * (omega[1] / rate),
                                   s * (omega[2] / rate)))
            size = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
            self.q = (q[0] / size, q[1] / size, q[2] / size, q[3] / size)

    def _predict(self, reading: ImuReading, dt: float) -> None:
        ax, ay, az = body_to_ned(rotation_matrix(self.q), reading.accel_frd)
        acc = (ax, ay, az + GRAVITY_M_S2)
        p, v = self.position, self.velocity
        for i in range(3):
            p[i] += v[i] * dt + 0.5 * acc[i] * dt * dt
            v[i] += acc[i] * dt

    def _update_acceleration(self, dt: float) -> None:
        """The acceleration estimate that the attitude filter expects the accelerometer to feel: the *corrected*
        velocity estimate differentiated (GPS corrections included), low-passed (``ACC_FILTER_S``).

        The GPS corrections must be in it: the predicted part alone is R_est f + g, which holds the attitude
        error itself, so the accelerometer correction would cancel and the attitude drift on the gyro alone
        (found as 5-10 deg roll and yaw errors after a minute that kept the vehicle from landing, issue #4)."""
        if dt <= 0.0 or not self._history:
            return
        blend = dt / (ACC_FILTER_S + dt)
        v, before = self.velocity, self._history[-1][2]
        self._acc_ned = tuple(a + blend * ((v[i] - before[i]) / dt - a)  # type: ignore[assignment]
                              for i, a in enumerate(self._acc_ned))

    def _gps(self, time_s: float, gps) -> None:
        lat, lon, alt = gps.lat * 1e-7, gps.lon * 1e-7, gps.alt * 1e-3
        vel = (gps.vn * 1e-2, gps.ve * 1e-2, gps.vd * 1e-2)
        if gps.fix_type < 3:
            return
        self._last_gps = time_s
        if self.home is None:
            self.home = Home(lat, lon, alt)  # where the vehicle stands at the first fix: heights relative to it
            self._set_mag_reference(lat, lon, alt)
            self.position[0] = self.position[1] = 0.0
            return
        measured = geodetic_to_ned(lat, lon, alt, self.home).tolist()
        past_p, past_v = self._state_at(time_s - GPS_DELAY_S)
        p, v = self.position, self.velocity
        p[0] += K_POS * (measured[0] - past_p[0])
        p[1] += K_POS * (measured[1] - past_p[1])
        p[2] += K_GPS_HEIGHT * (measured[2] - past_p[2])
        for i in range(3):
            v[i] += K_VEL * (vel[i] - past_v[i])

    def _set_mag_reference(self, lat: float, lon: float, alt: float) -> None:
        from pygeomag import GeoMag

        result = GeoMag().calculate(glat=lat, glon=lon, alt=alt / 1000.0, time=2026.95)
        self._mag_ref = (result.x, result.y, result.z)

    def _state_at(self, t: float) -> tuple[Sequence[float], Sequence[float]]:
        for stamp, p, v in reversed(self._history):
            if stamp <= t:
                return p, v
        return tuple(self.position), tuple(self.velocity)

    def estimate(self) -> Estimate:
        return Estimate(
            time_s=self._time,
            position_ned=np.array(self.position),
            velocity_ned=np.array(self.velocity),
            attitude_wxyz=np.array(self.q),
            rates_frd=np.array(self.rates),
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
