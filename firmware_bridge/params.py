"""The built-in firmware's parameters: controller gains and mission settings, by PX4-style names.

Readable and settable over MAVLink's parameter protocol (``gcs.py``); values are floats (MAV_PARAM_TYPE_REAL32)
except the enumerations and switches ``INTEGER`` lists, which go over the wire as MAV_PARAM_TYPE_INT32 (PX4's
byte-wise encoding) and are stored as whole numbers.  Gains are for the XSF in vehicles/xsf.toml (2.2 kg,
flexible arms): the rate loop stays well below the arms' first bending mode (9.4 Hz) so the controller does not
excite it.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass


@dataclass(frozen=True)
class ParamSpec:
    default: float
    minimum: float
    maximum: float
    description: str


SPECS: dict[str, ParamSpec] = {
    "MIS_TAKEOFF_ALT": ParamSpec(2.5, 0.5, 100.0, "take-off altitude when a take-off command gives none [m]"),
    "MPC_XY_CRUISE": ParamSpec(2.0, 0.2, 10.0, "horizontal cruise speed in missions [m/s]"),
    "MPC_Z_VEL_MAX_UP": ParamSpec(1.0, 0.2, 5.0, "maximum climb rate [m/s]"),
    "MPC_Z_VEL_MAX_DN": ParamSpec(0.7, 0.2, 3.0, "maximum descent rate [m/s]"),
    "MPC_LAND_SPEED": ParamSpec(0.5, 0.1, 2.0, "final descent speed when landing [m/s]"),
    "MPC_TILTMAX_AIR": ParamSpec(25.0, 5.0, 45.0, "maximum tilt [deg]"),
    "MPC_YAWRAUTO_MAX": ParamSpec(45.0, 5.0, 180.0, "maximum yaw rate in auto modes [deg/s]"),
    "NAV_ACC_RAD": ParamSpec(0.5, 0.1, 10.0, "waypoint acceptance radius, horizontal [m]"),
    "NAV_MC_ALT_RAD": ParamSpec(0.2, 0.05, 10.0, "waypoint acceptance radius, vertical [m]"),
    "MIS_YAW_ERR": ParamSpec(12.0, 1.0, 90.0, "heading error within which a waypoint's given yaw is reached [deg]"),
    "MPC_ACC_HOR": ParamSpec(1.5, 0.5, 10.0, "horizontal acceleration of the auto modes' set-point [m/s^2]"),
    "MPC_ACC_UP_MAX": ParamSpec(2.0, 0.5, 10.0, "upward acceleration of the auto modes' set-point [m/s^2]"),
    "MPC_ACC_DOWN_MAX": ParamSpec(1.5, 0.5, 10.0, "downward acceleration of the auto modes' set-point [m/s^2]"),
    "MPC_JERK_AUTO": ParamSpec(4.0, 0.5, 80.0, "jerk of the auto modes' set-point [m/s^3]"),
    "MPC_XY_TRAJ_P": ParamSpec(0.5, 0.0, 1.0, "gain pulling the auto set-point back onto its leg [1/s]"),
    "MPC_XY_ERR_MAX": ParamSpec(2.0, 0.1, 10.0, "horizontal lead of the set-point over the vehicle at most [m]"),
    "MPC_XY_P": ParamSpec(0.95, 0.0, 5.0, "position gain, horizontal [1/s]"),
    "MPC_Z_P": ParamSpec(1.5, 0.0, 5.0, "position gain, vertical [1/s]"),
    "MPC_XY_VEL_P": ParamSpec(2.4, 0.0, 10.0, "velocity P gain, horizontal [1/s]"),
    "MPC_XY_VEL_I": ParamSpec(0.4, 0.0, 10.0, "velocity I gain, horizontal [1/s^2]"),
    "MPC_XY_VEL_D": ParamSpec(0.2, 0.0, 2.0, "velocity D gain, horizontal [-]"),
    "MPC_Z_VEL_P": ParamSpec(4.0, 0.0, 20.0, "velocity P gain, vertical [1/s]"),
    "MPC_Z_VEL_I": ParamSpec(2.0, 0.0, 20.0, "velocity I gain, vertical [1/s^2]"),
    "MPC_Z_VEL_D": ParamSpec(0.0, 0.0, 2.0, "velocity D gain, vertical [-]"),
    "MC_ROLL_P": ParamSpec(6.0, 0.0, 20.0, "attitude gain, roll [1/s]"),
    "MC_PITCH_P": ParamSpec(6.0, 0.0, 20.0, "attitude gain, pitch [1/s]"),
    "MC_YAW_P": ParamSpec(1.0, 0.0, 10.0, "attitude gain, yaw [1/s] (low: yaw swivels rotors on flexible arms)"),
    "MC_ROLLRATE_P": ParamSpec(12.0, 0.0, 60.0, "rate gain, roll [1/s]: angular acceleration per rate error"),
    "MC_ROLLRATE_I": ParamSpec(4.0, 0.0, 60.0, "rate integral gain, roll [1/s^2]"),
    "MC_ROLLRATE_D": ParamSpec(0.0, 0.0, 2.0, "rate derivative gain, roll [-]"),
    "MC_PITCHRATE_P": ParamSpec(12.0, 0.0, 60.0, "rate gain, pitch [1/s]"),
    "MC_PITCHRATE_I": ParamSpec(4.0, 0.0, 60.0, "rate integral gain, pitch [1/s^2]"),
    "MC_PITCHRATE_D": ParamSpec(0.0, 0.0, 2.0, "rate derivative gain, pitch [-]"),
    "MC_YAWRATE_P": ParamSpec(2.0, 0.0, 60.0, "rate gain, yaw [1/s]"),
    "MC_YAWRATE_I": ParamSpec(1.0, 0.0, 60.0, "rate integral gain, yaw [1/s^2]"),
    "XSF_SWIVEL_FWD": ParamSpec(0.7, 0.0, 1.0, "share of forward force made by swivelling rotors 1 and 3 [-]"),
    "COM_DL_LOSS_T": ParamSpec(10.0, 1.0, 300.0, "ground-station link loss time-out [s]"),
    "MAV_SYS_ID": ParamSpec(1.0, 1.0, 254.0, "MAVLink system id of the vehicle (PX4's; instance N: N + 1)"),
    "NAV_DLL_ACT": ParamSpec(2.0, 0.0, 3.0, "link-loss action: 0 none, 2 return to launch, 3 land"),
    "COM_POS_FS_DELAY": ParamSpec(1.0, 0.1, 10.0, "GPS loss time-out before the position failsafe [s]"),
    "EST_GROUND_TRUTH": ParamSpec(0.0, 0.0, 1.0, "1: fly on HIL_STATE_QUATERNION ground truth, 0: estimator"),
}

INTEGER = frozenset({"MAV_SYS_ID", "NAV_DLL_ACT", "EST_GROUND_TRUTH"})  # INT32 parameters (as in PX4)


class ParamError(ValueError):
    """Unknown name or a value outside the parameter's range."""


class Params:
    """Thread-safe parameter table with PX4-style names (see ``SPECS``).

    A set replaces the whole table (copy on write, writers serialised by a lock), so a read is one dictionary look-up
    without a lock: the control loop reads some thirty values per cycle."""

    def __init__(self, overrides: dict[str, float] | None = None) -> None:
        self._lock = threading.Lock()
        self._values: dict[str, float] = {name: spec.default for name, spec in SPECS.items()}
        for name, value in (overrides or {}).items():
            self.set(name, value)

    def names(self) -> list[str]:
        return list(SPECS)

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def get(self, name: str) -> float:
        if name not in SPECS:
            raise ParamError(f"unknown parameter {name!r}")
        return self[name]

    def set(self, name: str, value: float) -> float:
        """Set a parameter; returns the stored value.  Raises ParamError for unknown names or bad values."""
        spec = SPECS.get(name)
        if spec is None:
            raise ParamError(f"unknown parameter {name!r}")
        value = float(value)
        if not math.isfinite(value) or not spec.minimum <= value <= spec.maximum:
            raise ParamError(f"{name} must lie in [{spec.minimum:g}, {spec.maximum:g}], got {value!r}")
        if name in INTEGER:
            value = float(round(value))
        with self._lock:
            self._values = {**self._values, name: value}
        return value
