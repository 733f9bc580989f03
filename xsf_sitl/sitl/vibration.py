"""Accelerometer vibration level and clipping, as ArduPilot defines them (its VIBE log message and MAVLink VIBRATION).

ArduPilot (``AP_InertialSensor::calc_vibration_and_clipping``): per axis of the accelerometer's specific force f,

    floor  = low-pass(f, 5 Hz)                      the slowly varying part (manoeuvres, gravity)
    vibe^2 = low-pass((f - floor)^2, 2 Hz)          the mean square of what is left: f high-passed at 5 Hz
    vibe   = sqrt(vibe^2)                           m/s^2; below 30 normally fine, above 60 trouble

with first-order low-pass filters (``LowPassFilter``: y += (x - y) dt / (dt + 1 / (2 pi f_c))), and a clip counted
for every sample with an axis beyond 15.5 g (``AP_INERTIAL_SENSOR_ACCEL_CLIP_THRESH_MSS``).  For a sinusoid of
amplitude A well above 5 Hz the level settles at A / sqrt(2), its rms.

The samples are those the autopilot receives (``sensors.SensorSuite.imu``, one per exchange: 250 Hz), so vibration
above the exchange's Nyquist frequency (125 Hz) appears aliased, as it would to an autopilot sampling the IMU there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..vehicle import GRAVITY_M_S2

FLOOR_CUTOFF_HZ = 5.0
VIBE_CUTOFF_HZ = 2.0
CLIP_THRESHOLD_M_S2 = 15.5 * GRAVITY_M_S2


def _low_pass_gain(dt: float, cutoff_hz: float) -> float:
    """ArduPilot's first-order low-pass gain alpha = dt / (dt + RC), RC = 1 / (2 pi f_c)."""
    return dt / (dt + 1.0 / (2.0 * math.pi * cutoff_hz))


@dataclass(frozen=True)
class VibrationReport:
    """Largest vibration level per axis (m/s^2, FRD) over a run, its mean over the run, and the clip count."""

    max_m_s2: tuple[float, float, float]
    mean_m_s2: tuple[float, float, float]
    clips: int
    samples: int

    def text(self) -> str:
        mx, mean = (", ".join(f"{v:.2f}" for v in values) for values in (self.max_m_s2, self.mean_m_s2))
        return f"vibration (VIBE x, y, z) max {mx} m/s^2, mean {mean}; accelerometer clips {self.clips}"


class VibrationMonitor:
    """Feed it each accelerometer sample (specific force, body axes, m/s^2) with the time since the previous one."""

    def __init__(self) -> None:
        self._floor: np.ndarray | None = None
        self._mean_square = np.zeros(3)
        self._max = np.zeros(3)
        self._sum = np.zeros(3)
        self.samples = 0
        self.clips = 0

    @property
    def level_m_s2(self) -> np.ndarray:
        """The current vibration level per axis (ArduPilot's VIBE.VibeX/Y/Z)."""
        return np.sqrt(self._mean_square)

    def add(self, specific_force_m_s2: np.ndarray, dt: float) -> None:
        f = np.asarray(specific_force_m_s2, dtype=float)
        if np.any(np.abs(f) > CLIP_THRESHOLD_M_S2):
            self.clips += 1
        if self._floor is None:
            self._floor = f.copy()  # ArduPilot's filter starts at its first sample
        else:
            self._floor += (f - self._floor) * _low_pass_gain(dt, FLOOR_CUTOFF_HZ)
        d = f - self._floor
        self._mean_square += (d * d - self._mean_square) * _low_pass_gain(dt, VIBE_CUTOFF_HZ)
        level = self.level_m_s2
        np.maximum(self._max, level, out=self._max)
        self._sum += level
        self.samples += 1

    def report(self) -> VibrationReport:
        mean = self._sum / max(self.samples, 1)
        return VibrationReport(tuple(float(v) for v in self._max), tuple(float(v) for v in mean), self.clips,
                               self.samples)
