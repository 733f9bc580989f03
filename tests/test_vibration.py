"""ArduPilot's accelerometer vibration level (VIBE) and clip count (``xsf_sitl.sitl.vibration``).

References: closed forms.  ArduPilot's floor filter is the discrete first-order low-pass y_k = y_{k-1} + a (x_k -
y_{k-1}), a = dt / (dt + 1 / (2 pi 5 Hz)), so what is left, x - y, is x through the high-pass
H(z) = (1 - a)(1 - 1/z) / (1 - (1 - a)/z); a sinusoid of amplitude A at f then has the rms A |H(e^{i 2 pi f dt})| /
sqrt(2).  A constant input has no vibration; a sample with an axis beyond 15.5 g is one clip.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from xsf_sitl.sitl.vibration import CLIP_THRESHOLD_M_S2, VibrationMonitor

DT = 0.004  # one exchange: the autopilot's IMU rate (250 Hz)
G = 9.80665


def _high_pass_gain(frequency_hz: float) -> float:
    a = DT / (DT + 1.0 / (2.0 * math.pi * 5.0))
    z = np.exp(2j * math.pi * frequency_hz * DT)
    return float(abs((1.0 - a) * (1.0 - 1.0 / z) / (1.0 - (1.0 - a) / z)))


def _feed(samples: np.ndarray) -> VibrationMonitor:
    monitor = VibrationMonitor()
    for f in samples:
        monitor.add(f, DT)
    return monitor


@pytest.mark.parametrize("frequency_hz, amplitude", [(20.0, 3.0), (40.0, 30.0), (97.0, 10.0)])
def test_a_sinusoid_reads_its_high_passed_rms(frequency_hz: float, amplitude: float) -> None:
    """20 s at 250 Hz, the level averaged over the last 5 s.  Tolerance 1 %: the 2 Hz filter leaves a ripple of the
    squared sinusoid's 2f component (amplitude about 2 / (2f) of the mean square), which the 5 s average takes out
    but for a fraction of a period."""
    t = np.arange(0.0, 20.0, DT)
    f = np.zeros((t.size, 3))
    f[:, 0] = amplitude * np.sin(2 * math.pi * frequency_hz * t)
    f[:, 2] = -G  # gravity: constant, no vibration
    monitor = VibrationMonitor()
    levels = []
    for k, sample in enumerate(f):
        monitor.add(sample, DT)
        if t[k] >= 15.0:
            levels.append(monitor.level_m_s2.copy())
    level = np.mean(levels, axis=0)
    assert level[0] == pytest.approx(amplitude * _high_pass_gain(frequency_hz) / math.sqrt(2.0), rel=0.01)
    assert level[1] == 0.0 and level[2] < 1e-9  # the constant axes: nothing (z: rounding of the start only)
    report = monitor.report()
    assert report.samples == t.size and report.clips == 0
    assert report.max_m_s2[0] >= level[0] and report.max_m_s2[0] < 1.2 * amplitude / math.sqrt(2.0)


def test_a_slow_manoeuvre_is_not_vibration() -> None:
    """A 0.2 Hz swing of 5 m/s^2 (a vehicle rocking): the 5 Hz floor follows it, what is left is |H| = 4 % of it.
    The squared residue (0.4 Hz) passes the 2 Hz filter, so the level swings up to about that amplitude, 0.2 m/s^2
    (bound: 1.2 times it, for the filter's start); ArduPilot calls 30 m/s^2 fine."""
    t = np.arange(0.0, 20.0, DT)
    f = np.column_stack([5.0 * np.sin(2 * math.pi * 0.2 * t), np.zeros_like(t), np.full_like(t, -G)])
    level = _feed(f).report().max_m_s2[0]
    assert level < 1.2 * 5.0 * _high_pass_gain(0.2)


def test_clips_count_samples_beyond_15_5_g() -> None:
    """Each sample with any axis beyond 15.5 g is one clip, whichever the sign and however many axes."""
    f = np.full((10, 3), 0.0)
    f[2, 0] = CLIP_THRESHOLD_M_S2 * 1.01
    f[5, 1] = -CLIP_THRESHOLD_M_S2 * 1.5
    f[7] = CLIP_THRESHOLD_M_S2 * 1.1  # three axes at once: one sample, one clip
    f[8, 2] = CLIP_THRESHOLD_M_S2 * 0.99
    assert _feed(f).report().clips == 3
    assert CLIP_THRESHOLD_M_S2 == pytest.approx(15.5 * G)
