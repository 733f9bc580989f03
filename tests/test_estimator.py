"""The built-in firmware's state estimator against the simulator's truth, fed the same MAVLink frames as in flight.

The vehicle rests on the ground (rigid model, motors off); the sensors (noise, turn-on biases, the seed's) go
through ``xsf_sitl.wire.hil`` into HIL_SENSOR / HIL_GPS messages, as ``sitl/endpoint.py`` sends them, and into the
estimator as the firmware reads them.  The attitude filter's acceleration compensation must not cancel its own
accelerometer correction: an attitude error would then persist and grow (5-10 deg after a minute).
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from firmware_bridge.estimator import K_ACC, K_MAG, StateEstimator, _quat_mul, read_sensor  # noqa: E402
from xsf_sitl.wire.geodesy import DEFAULT_HOME  # noqa: E402
from xsf_sitl.wire.hil import EXCHANGE_PERIOD_S, hil_gps_fields, hil_sensor_fields  # noqa: E402
from xsf_sitl.sitl.sensors import SensorSuite  # noqa: E402
from xsf_sitl.dynamics.simulation import Simulation  # noqa: E402
from xsf_sitl.vehicle import load_vehicle  # noqa: E402

PERIOD_S = EXCHANGE_PERIOD_S  # one HIL_SENSOR per cycle, mag and baro every one, GPS when due


def _rotation(axis: int, angle: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of a rotation by ``angle`` about body axis ``axis``."""
    q = np.zeros(4)
    q[0] = math.cos(angle / 2)
    q[1 + axis] = math.sin(angle / 2)
    return q


def _attitude_error_deg(q_est: np.ndarray, q_true: np.ndarray) -> np.ndarray:
    """Roll, pitch and yaw error (deg) of the estimate: the small rotation from the truth to it, in body axes."""
    w, x, y, z = _quat_mul(q_true * np.array([1.0, -1.0, -1.0, -1.0]), q_est)
    return np.degrees(2.0 * np.array([x, y, z]) * math.copysign(1.0, w))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_attitude_error_decays_at_rest(seed):
    """A 5 deg roll, 5 deg pitch and 10 deg yaw error at the start is gone within 30 s, down to what the sensor
    biases must leave in a complementary filter (Mahony's, with a gyro-bias integrator):

    - roll, pitch: an accelerometer bias b tilts the sensed gravity by b_y / g and b_x / g; a gyro bias w not yet
      learnt leaves w / K_ACC (the bias integrator's time constant is K_ACC / (K_ACC K_BIAS) = 50 s, so most of it
      is still there at 30 s).  The seed's turn-on biases (0.05 m/s^2 and 0.003 rad/s sigma per axis) are the
      simulator's truth, read from the sensor suite.  The error (mean over the last 2 s) must lie within that
      band + 0.15 deg (noise 0.016 m/s^2 per sample, the bias drifts, the GPS corrections that move the
      acceleration estimate).
    - yaw: a gyro bias w_z not yet learnt leaves w_z / K_MAG; + 0.5 deg (magnetometer noise, 0.06 % of the field).
    """
    vehicle = load_vehicle("vehicles/xsf.toml")
    sim = Simulation(vehicle, "rigid", 1e-3)
    sensors = SensorSuite(vehicle, DEFAULT_HOME, seed=seed)
    mav = mavlink.MAVLink(None)
    estimator = StateEstimator()
    errors = []
    for k in range(int(30.0 / PERIOD_S)):
        state = sim.state
        t_usec = (k + 1) * int(PERIOD_S * 1e6)
        imu = sensors.imu(state, PERIOD_S)
        sensor = mav.hil_sensor_encode(**hil_sensor_fields(imu, sensors.baro(state), sensors.mag(state), t_usec))
        fix = sensors.gps(state)
        gps = mav.hil_gps_encode(**hil_gps_fields(fix, t_usec)) if fix is not None else None
        estimator.update(t_usec * 1e-6, read_sensor(sensor), gps)
        if k == 10:  # aligned by now: knock the attitude off by 5, 5 and 10 deg
            for axis, deg in ((0, 5.0), (1, 5.0), (2, 10.0)):
                estimator.q = _quat_mul(estimator.q, _rotation(axis, math.radians(deg)))
        errors.append(_attitude_error_deg(estimator.q, state.attitude_wxyz))
        for _ in range(4):
            sim.step([0.0] * 4, [0.0, 0.0], 1e-3)
    errors = np.array(errors)
    assert np.abs(errors[15]).max() > 4.0, errors[15]  # the perturbation took
    last = np.abs(errors[-int(2.0 / PERIOD_S):].mean(axis=0))  # over the last 2 s
    accel_tilt = np.degrees(np.abs(np.asarray(sensors._accel_bias)[[1, 0]]) / 9.81)  # roll from b_y, pitch from b_x
    gyro_tilt = np.degrees(np.abs(sensors._gyro_bias[:2]) / K_ACC)
    assert (last[:2] <= accel_tilt + gyro_tilt + 0.15).all(), (last, accel_tilt, gyro_tilt)
    assert last[2] <= np.degrees(abs(sensors._gyro_bias[2]) / K_MAG) + 0.5, last
