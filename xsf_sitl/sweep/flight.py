"""One flight of a sweep: ``fly``'s code path (:func:`~xsf_sitl.commands.fly.fly_mission`, the rig of
``sitl/rig.py``) run for a :class:`~xsf_sitl.sweep.spec.Flight`, its result one plain dict, a row of
``flights.parquet``.  The Ray task of a sweep calls :func:`run_flight`; so can anyone, without Ray.

Each flight has its own ports, as every ``fly`` has: the firmware and the simulator bind ephemeral ones and report
them (``sitl/rig.py``), so flights side by side never share one; the firmware streams to nobody (``--gcs-output
none``: one ground station would see every flight as the same vehicle), fly's own ground-station link drives it.

The row's metrics are ``fly``'s summary (``FlySummary``) and two more from the same true states as ``fly --csv``'s
rows, over the states the path error is taken on (higher than ``TRACKED_ABOVE_M`` above the start):

- altitude error: the vertical part of the offset from the nearest point of the planned path
  (``PathDistance.offset``), its largest magnitude;
- attitude error: the tilt of the body from level, acos(e_z . b_z) = acos(1 - 2 (q_x^2 + q_y^2)), the angle between
  its down axis and the vertical (the XSF's attitude set-point in hover; in forward flight the pitch that its
  swivelling rotors do not take over), its rms.

``trajectory_sha256`` is the SHA-256 of the CSV ``fly --csv`` writes for the flight: the same inputs give the same
file, byte for byte, whoever flies it.
"""

from __future__ import annotations

import hashlib
import math
import os
import socket
import tempfile
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np

from ..commands.fly import TRACKED_ABOVE_M, PathDistance, fly_mission, mission_path
from ..dynamics.simulation import State
from ..wire.geodesy import DEFAULT_HOME
from ..wire.mission_file import load_mission
from .spec import Flight, vehicle_with_overrides

ERROR = "error"  # the outcome of a flight that raised before it had a summary
INTERRUPTED = "interrupted"
REDONE = frozenset({ERROR, INTERRUPTED})  # outcomes that ``--resume`` flies again: not a result of the flight


class TrackingMetrics:
    """Altitude and attitude error of the tracked states (module docstring); a trajectory observer of
    ``fly_mission``, the first state it sees taken as the start (the vehicle at rest before take-off)."""

    def __init__(self, path_ned: np.ndarray) -> None:
        self._distance = PathDistance(path_ned)
        self._start: np.ndarray | None = None
        self._tilt_sum_sq = 0.0
        self._count = 0
        self.max_altitude_error_m: float | None = None

    def observe(self, s: State) -> None:
        if self._start is None:
            self._start = s.position_ned_m.copy()
        rel = s.position_ned_m - self._start
        if -rel[2].item() <= TRACKED_ABOVE_M:
            return
        error = abs(self._distance.offset(rel)[2].item())
        self.max_altitude_error_m = max(self.max_altitude_error_m or 0.0, error)
        _, qx, qy, _ = s.attitude_wxyz.tolist()
        tilt = math.acos(min(1.0, max(-1.0, 1.0 - 2.0 * (qx * qx + qy * qy))))
        self._tilt_sum_sq += tilt * tilt
        self._count += 1

    @property
    def attitude_error_rms_deg(self) -> float | None:
        return math.degrees(math.sqrt(self._tilt_sum_sq / self._count)) if self._count else None


def run_flight(flight: Flight, record_dir: str | None = None) -> dict[str, Any]:
    """Fly ``flight`` as ``fly`` does and return its row; never raises for a failing flight (a row with its
    ``outcome`` and ``reason``).  ``record_dir``: write the flight's Rerun recording there, ``FLIGHT_ID.rrd``."""
    wall0 = time.monotonic()
    row = failed_row(flight, "")
    try:
        with tempfile.TemporaryDirectory(prefix="xsf-sweep-") as folder:
            vehicle = vehicle_with_overrides(flight.vehicle, flight.overrides, folder)
            metrics = TrackingMetrics(mission_path(load_mission(flight.mission), DEFAULT_HOME))
            csv_path = Path(folder) / "trajectory.csv"
            record = None if record_dir is None else {
                "path": str(Path(record_dir) / f"{flight.flight_id}.rrd"), "spawn": False, "connect": None,
                "serve_web": False}
            summary = fly_mission(vehicle, flight.mission, flight.model, flight.seed, csv_path=str(csv_path),
                                  record=record, quiet=True, log=lambda line: None,
                                  trajectory_observers=[metrics.observe], gcs_outputs=("none",),
                                  wind=flight.wind_spec(), stop_outside_linear_range=flight.stop_outside_linear_range,
                                  params=dict(flight.params))
            digest = hashlib.sha256(csv_path.read_bytes()).hexdigest()
    except Exception as exc:  # the flight could not be flown: a row saying why, the sweep goes on
        row["reason"] = f"{type(exc).__name__}: {exc}"
    else:
        vibe = summary.vibration
        row.update({
            "outcome": summary.outcome.name.lower(),
            "reason": summary.reason,
            "sim_time_s": summary.sim_time_s,
            "flight_time_s": summary.flight_time_s,
            "path_rms_m": summary.tracking_rms_m,
            "path_max_m": summary.tracking_max_m,
            "max_altitude_m": summary.max_altitude_m,
            "max_altitude_error_m": metrics.max_altitude_error_m,
            "max_arm_deflection_m": summary.max_arm_deflection_m,
            "max_blade_deflection_m": summary.max_blade_deflection_m,
            "vibe_max_m_s2": max(vibe.max_m_s2),
            "vibe_x_m_s2": vibe.max_m_s2[0],
            "vibe_y_m_s2": vibe.max_m_s2[1],
            "vibe_z_m_s2": vibe.max_m_s2[2],
            "accel_clips": vibe.clips,
            "attitude_error_rms_deg": metrics.attitude_error_rms_deg,
            "landed": summary.landed,
            "outside_linear_range": summary.linear_range.exceeded,
            "firmware_warnings": "; ".join(summary.warnings),
            "trajectory_sha256": digest,
        })
    row["wall_time_s"] = time.monotonic() - wall0
    return row


def failed_row(flight: Flight, reason: str) -> dict[str, Any]:
    """The row of a flight that was not flown (outcome ``error``): its key, id and values, who ran it, why."""
    return {"flight_id": flight.flight_id, **flight.columns(), "outcome": ERROR, "reason": reason,
            "run_id": uuid.uuid4().hex, "host": socket.gethostname(), "pid": os.getpid(), "key": flight.key}
