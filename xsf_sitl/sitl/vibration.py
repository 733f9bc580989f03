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
from collections.abc import Sequence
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
    """Feed it each accelerometer sample (specific force, body axes, m/s^2) with the time since the previous one.

    The filters run per axis on plain floats: one sample per exchange, three components."""

    def __init__(self) -> None:
        self._floor: list[float] | None = None
        self._mean_square = [0.0, 0.0, 0.0]
        self._max = [0.0, 0.0, 0.0]
        self._sum = [0.0, 0.0, 0.0]
        self._gains = (math.nan, 0.0, 0.0)  # (dt, floor gain, vibe gain) of the last sample interval
        self.samples = 0
        self.clips = 0

    @property
    def level_m_s2(self) -> np.ndarray:
        """The current vibration level per axis (ArduPilot's VIBE.VibeX/Y/Z)."""
        return np.sqrt(self._mean_square)

    def add(self, specific_force_m_s2: Sequence[float], dt: float) -> None:
        f = np.asarray(specific_force_m_s2, dtype=float).tolist()
        if any(abs(v) > CLIP_THRESHOLD_M_S2 for v in f):
            self.clips += 1
        if self._gains[0] != dt:
            self._gains = (dt, _low_pass_gain(dt, FLOOR_CUTOFF_HZ), _low_pass_gain(dt, VIBE_CUTOFF_HZ))
        _, floor_gain, vibe_gain = self._gains
        first = self._floor is None
        if first:
            self._floor = list(f)  # ArduPilot's filter starts at its first sample
        floor, mean_square = self._floor, self._mean_square
        for i in range(3):
            if not first:
                floor[i] += (f[i] - floor[i]) * floor_gain
            d = f[i] - floor[i]
            mean_square[i] += (d * d - mean_square[i]) * vibe_gain
            level = math.sqrt(mean_square[i])
            self._max[i] = max(self._max[i], level)
            self._sum[i] += level
        self.samples += 1

    def report(self) -> VibrationReport:
        n = max(self.samples, 1)
        return VibrationReport(tuple(self._max), tuple(v / n for v in self._sum), self.clips,  # type: ignore[arg-type]
                               self.samples)
