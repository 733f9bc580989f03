"""Cascaded PID flight control of the XSF and its mixer (paper §3: "controlled by a simple P.I.D. law").

position --P--> velocity --PID--> acceleration -> thrust vector -> attitude --P--> body rates --PI--> torques
-> mixer -> four motor commands and the two swivels.

The XSF's own features (paper §1, Fig. 2):
- Forward flight uses the swivelling rotors 1 and 3: a share ``XSF_SWIVEL_FWD`` of the force wanted along the
  heading is made by tilting both rotors forward (up to +-20 deg) instead of pitching the whole vehicle.
- Yaw: each opposite pair of rotors spins in opposite directions, so the four motor speeds cannot make a yaw
  torque independent of roll and pitch (the motors' drag torque is c (tau_x - tau_y) / R whatever the split);
  the mixer makes yaw by tilting rotors 1 and 3 in opposite directions and subtracts the drag torque that roll and
  pitch bring.
- Saturation: attitude first.  The collective thrust is lowered (or raised) until every rotor is within its range;
  only if that is impossible are the torques scaled down.

Mixer (rotor j at r_j, thrust f_j; R the arm radius, c = k_D / k_L; rotors 1..4 at +y, +x, -y, -x):
    tau_x = R (f3 - f1),  tau_y = R (f2 - f4),  tau_z,motors = c (-f1 - f2 + f3 + f4)
    swivels: F_j = f_j sin(beta_j) forward, F1 + F3 = F_x,  tau_z,swivel = R (F3 - F1)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from xsf_sitl.wire.rotation import cross3, rotation_matrix
from xsf_sitl.vehicle import GRAVITY_M_S2

from .airframe import Airframe
from .commander import Estimate, Setpoint
from .params import Params

IDLE_COMMAND = 0.15  # armed on the ground: rotors turning slowly
MIN_THRUST_SHARE = 0.05  # in flight no rotor goes below 5 % of its maximum thrust
MAX_RATE_RAD_S = np.array([3.0, 3.0, 1.5])
INTEGRATOR_LIMIT = np.array([3.0, 3.0, 3.0])
TOUCHDOWN_THRUST_SHARE = 0.2  # collective on the ground after touch-down, share of hover thrust
TOUCHDOWN_RAMP_PER_S = 1.0  # how fast it gets there: hover thrust per second


@dataclass
class Actuation:
    motors: list[float]  # 4 commands 0..1, rotors 1..4
    swivels: list[float]  # rotors 1 and 3, -1..1, positive tilts thrust forward
    thrust_n: float = 0.0
    torque_nm: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def controls(self) -> list[float]:
        """HIL_ACTUATOR_CONTROLS order of the default vehicle mapping: motors 0..3, swivels 4, 5."""
        return [*self.motors, *self.swivels] + [0.0] * 10


class FlightController:
    """The cascade; ``update(estimate, setpoint, dt)`` returns the actuation for one cycle."""

    def __init__(self, airframe: Airframe, params: Params) -> None:
        self.airframe = airframe
        self.params = params
        self.reset()

    def reset(self) -> None:
        self._vel_integral = np.zeros(3)
        self._rate_integral = np.zeros(3)
        self._thrust = 0.0

    # ---------------------------------------------------------------------------------------------- cascade
    def update(self, est: Estimate, sp: Setpoint, dt: float) -> Actuation:
        if sp.kind == "off":
            self.reset()
            return Actuation([0.0] * 4, [0.0, 0.0])
        if sp.kind == "idle":
            self.reset()
            return Actuation([IDLE_COMMAND] * 4, [0.0, 0.0])
        if sp.kind == "touchdown":
            return self._touchdown(est, sp, dt)
        p = self.params
        af = self.airframe
        # position -> velocity
        error = sp.position_ned - est.position_ned
        vel_sp = sp.velocity_ned.copy()
        vel_sp[:2] += p["MPC_XY_P"] * error[:2]
        vel_sp[2] += p["MPC_Z_P"] * error[2]
        if sp.descend:  # the set-point's descent rate, whatever the height
            vel_sp[2] = sp.velocity_ned[2]
        horizontal = np.linalg.norm(vel_sp[:2])
        limit = max(p["MPC_XY_CRUISE"], np.linalg.norm(sp.velocity_ned[:2])) * 1.2
        if horizontal > limit:
            vel_sp[:2] *= limit / horizontal
        vel_sp[2] = float(np.clip(vel_sp[2], -p["MPC_Z_VEL_MAX_UP"], p["MPC_Z_VEL_MAX_DN"]))
        # velocity -> acceleration (PID, derivative on the measurement through the acceleration feed-back)
        verr = vel_sp - est.velocity_ned
        kp = np.array([p["MPC_XY_VEL_P"], p["MPC_XY_VEL_P"], p["MPC_Z_VEL_P"]])
        ki = np.array([p["MPC_XY_VEL_I"], p["MPC_XY_VEL_I"], p["MPC_Z_VEL_I"]])
        self._vel_integral = np.clip(self._vel_integral + ki * verr * dt, -INTEGRATOR_LIMIT, INTEGRATOR_LIMIT)
        acc_sp = sp.acceleration_ned + kp * verr + self._vel_integral
        # acceleration -> thrust vector (NED): m a = F + m g
        force = af.mass_kg * (acc_sp - np.array([0.0, 0.0, GRAVITY_M_S2]))
        force[2] = min(force[2], -0.2 * af.hover_thrust_n)  # always some upward thrust
        yaw_sp = sp.yaw_rad
        rot = rotation_matrix(est.attitude_wxyz)
        # the swivels take a share of the force along the body's actual (horizontal) x axis; half of their range
        # at most, so that the differential swivel keeps its authority over yaw
        body_x = np.array([rot[0, 0], rot[1, 0], 0.0])
        body_x /= max(np.linalg.norm(body_x), 1e-6)
        fwd_max = 0.5 * 2.0 * 0.25 * af.hover_thrust_n * math.sin(af.swivel_max_rad)
        forward = float(np.clip(p["XSF_SWIVEL_FWD"] * float(force @ body_x), -fwd_max, fwd_max))
        tilt_force = force - forward * body_x
        # tilt limit
        tilt_max = math.radians(p["MPC_TILTMAX_AIR"])
        h = np.linalg.norm(tilt_force[:2])
        if h > -tilt_force[2] * math.tan(tilt_max):
            tilt_force[:2] *= -tilt_force[2] * math.tan(tilt_max) / h
        b3 = -tilt_force / np.linalg.norm(tilt_force)
        thrust = float(-tilt_force @ rot[:, 2])
        self._thrust = thrust
        return self.mix(thrust, self._torque(est, rot, b3, yaw_sp, dt), forward)

    def _torque(self, est: Estimate, rot: np.ndarray, b3: np.ndarray, yaw_sp: float, dt: float) -> np.ndarray:
        """Attitude (thrust axis ``b3`` and yaw set-point) --P--> body rates --PI--> torques."""
        p = self.params
        heading = np.array([math.cos(yaw_sp), math.sin(yaw_sp), 0.0])
        # desired frame from b3 and the yaw set-point (geometric error, Lee et al.)
        b2 = cross3(b3, heading)
        b2 /= np.linalg.norm(b2)
        rot_d = np.column_stack([cross3(b2, b3), b2, b3])
        e = rot_d.T @ rot - rot.T @ rot_d
        e_r = 0.5 * np.array([e[2, 1], e[0, 2], e[1, 0]])
        k_att = np.array([p["MC_ROLL_P"], p["MC_PITCH_P"], p["MC_YAW_P"]])
        rate_sp = np.clip(-k_att * e_r, -MAX_RATE_RAD_S, MAX_RATE_RAD_S)
        rerr = rate_sp - est.rates_frd
        k_rate = np.array([p["MC_ROLLRATE_P"], p["MC_PITCHRATE_P"], p["MC_YAWRATE_P"]])
        k_rate_i = np.array([p["MC_ROLLRATE_I"], p["MC_PITCHRATE_I"], p["MC_YAWRATE_I"]])
        self._rate_integral = np.clip(self._rate_integral + k_rate_i * rerr * dt, -2.0, 2.0)
        inertia = self.airframe.inertia_kg_m2
        omega = est.rates_frd
        return inertia * (k_rate * rerr + self._rate_integral) + cross3(omega, inertia * omega)

    def _touchdown(self, est: Estimate, sp: Setpoint, dt: float) -> Actuation:
        """On the ground with the motors still on (land detector's ground contact): level, no integrators (they
        would wind up against the ground), swivels centred, collective ramped down to ``TOUCHDOWN_THRUST_SHARE``
        of hover at ``TOUCHDOWN_RAMP_PER_S`` (PX4 likewise lowers the thrust once it senses ground contact)."""
        hover = self.airframe.hover_thrust_n
        self._vel_integral[:] = 0.0
        self._thrust = max(TOUCHDOWN_THRUST_SHARE * hover, self._thrust - TOUCHDOWN_RAMP_PER_S * hover * dt)
        rot = rotation_matrix(est.attitude_wxyz)
        torque = self._torque(est, rot, np.array([0.0, 0.0, -1.0]), sp.yaw_rad, dt)
        self._rate_integral[:] = 0.0  # P only: an integral would wind up against the ground
        return self.mix(self._thrust, torque, 0.0, yaw_by_swivel=False)

    @property
    def thrust_share(self) -> float:
        """The last collective thrust command as a share of hover thrust (the land detector's low-thrust test)."""
        return self._thrust / self.airframe.hover_thrust_n

    # ---------------------------------------------------------------------------------------------- mixer
    def mix(self, thrust: float, torque: np.ndarray, forward: float, yaw_by_swivel: bool = True) -> Actuation:
        """Collective thrust, body torques and the swivels' forward force -> motor and swivel commands
        (``yaw_by_swivel`` False: swivels centred, no yaw torque)."""
        af = self.airframe
        r, c = af.arm_radius_m, af.torque_ratio_m
        f_max, f_min = af.max_thrust_n, MIN_THRUST_SHARE * af.max_thrust_n
        tx, ty, tz = (float(v) for v in torque)

        def split(t: float, scale: float) -> np.ndarray:
            a, b = scale * tx / (2 * r), scale * ty / (2 * r)
            return np.array([t / 4 - a, t / 4 + b, t / 4 + a, t / 4 - b])

        scale = 1.0
        for _ in range(2):  # attitude first: move the collective, then scale the torques if still out of range
            f = split(thrust, scale)
            if f.max() > f_max:
                f -= f.max() - f_max
            if f.min() < f_min:
                f += f_min - f.min()
            if f.max() <= f_max + 1e-9:
                break
            spread = (np.abs(tx) + np.abs(ty)) / (2 * r)
            scale = min(1.0, max(0.0, (f_max - f_min) / (2 * spread))) if spread > 0 else 1.0
        # yaw by the swivels: what the motors' drag torque does not give
        tz_motors = c * (-f[0] - f[1] + f[2] + f[3])
        delta = (tz - tz_motors) / r if yaw_by_swivel else 0.0
        sw_forces = np.array([(forward - delta) / 2.0, (forward + delta) / 2.0])  # rotors 1, 3
        swivels = []
        for k, j in enumerate((0, 2)):
            s = float(np.clip(sw_forces[k] / max(f[j], 1e-6), -math.sin(af.swivel_max_rad), math.sin(af.swivel_max_rad)))
            beta = math.asin(s)
            f[j] = min(f_max, f[j] / math.cos(beta))  # keep the vertical share
            swivels.append(beta / af.swivel_max_rad)
        motors = [float(min(1.0, math.sqrt(max(fj, 0.0) / af.lift_coefficient) / af.max_speed_rad_s)) for fj in f]
        return Actuation(motors, swivels, float(f.sum()), np.array([tx, ty, tz]))
