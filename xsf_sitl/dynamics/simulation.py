"""The simulation API: actuator commands and a time span in, the full state of the XSF out.

    sim = Simulation(load_vehicle("vehicles/xsf.toml"), model="flexible")
    state = sim.step(motors=[0.55] * 4, swivels=[0.0, 0.0], dt=0.004)

This is the only way the MAVLink endpoint, the autopilot side and the recorder touch the physics: they write
commands and read :class:`State`.  The model (``flexible.py`` or ``rigid.py``) is separate from this loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .actuators import N_COMMANDS, actuator_parameters
from .flexible import R_AZIMUTH, R_SPEED, R_SWIVEL, workspace
from .integrator import NON_FINITE, NOT_POSITIVE_DEFINITE, run_steps
from .models import MODEL_FLEXIBLE, MODEL_RIGID, assemble_model
from .rigid import build_rigid_tables
from .rotation import euler_from_quat, quat_to_matrix
from .structure import (
    S_GRAVITY,
    S_KD,
    S_KL,
    DofLayout,
    body_names,
    build_tables,
    default_step_s,
    structural_stiffness,
)
from ..vehicle import GRAVITY_M_S2, Vehicle

MODELS = ("flexible", "rigid")
RIGID_STEP_S = 0.001  # no structural modes to resolve: the rigid model's step is set by the motor and the ground
LINEAR_BEAM_LIMIT = 0.25  # tip deflection / length beyond which the linear beam model is meaningless


class SimulationError(RuntimeError):
    """The integration cannot go on (non-finite state, deflection beyond the linear range); the last good state
    is kept in ``Simulation.state``."""


@dataclass(frozen=True)
class State:
    """Full state of the vehicle at ``time_s``.  SI units; inertial frame NED at home, body frame FRD.

    Arm tip deflections are (lateral, vertical) in the arm's axes (x along the arm, z down); blade tip deflections
    (lag, flap) in the blade's axes (lag towards increasing azimuth, flap along the rotor axis, down when not
    swivelled).  Rotors are indexed 0..3 for the XSF's rotors 1..4.
    """

    time_s: float
    position_ned_m: np.ndarray
    velocity_ned_m_s: np.ndarray
    acceleration_ned_m_s2: np.ndarray
    attitude_wxyz: np.ndarray
    angular_velocity_frd_rad_s: np.ndarray
    angular_acceleration_frd_rad_s2: np.ndarray
    modal_coords: np.ndarray
    modal_rates: np.ndarray
    arm_tip_deflection_m: np.ndarray  # (4, 2)
    blade_tip_deflection_m: np.ndarray  # (4, 2, 2)
    rotor_speed_rad_s: np.ndarray
    rotor_azimuth_rad: np.ndarray
    swivel_rad: np.ndarray
    rotor_thrust_n: np.ndarray
    rotor_torque_nm: np.ndarray

    @property
    def euler_rad(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw), for display only."""
        return euler_from_quat(self.attitude_wxyz)

    @property
    def rotation_body_to_ned(self) -> np.ndarray:
        m = np.empty((3, 3))
        quat_to_matrix(self.attitude_wxyz, m)
        return m


class Simulation:
    """Steps one vehicle model with fixed-step Newmark; see ``docs/model.md``.

    ``model``: "flexible" (floating-frame flexible multibody model) or "rigid" (Newton-Euler).  ``step_s``: the
    integration step (default: from the vehicle's modes and rotor speed, ``structure.default_step_s``).
    ``fixed_base`` clamps the central body in place (a test stand).  ``on_ground``: start resting on the landing
    gear with the arms sagging under their weight (else at the origin, undeformed, in free fall).  ``gravity``,
    ``aerodynamics`` and ``centrifugal_stiffening`` switch those terms off for validation runs; ``corrections`` is the number of Newton
    corrections per step (docs/model.md, "Time integration").
    """

    def __init__(
        self,
        vehicle: Vehicle,
        model: str = "flexible",
        step_s: float | None = None,
        *,
        fixed_base: bool = False,
        on_ground: bool = True,
        gravity: bool = True,
        aerodynamics: bool = True,
        centrifugal_stiffening: bool = True,
        corrections: int = 1,
    ) -> None:
        if model not in MODELS:
            raise ValueError(f"unknown model {model!r}: choose one of {', '.join(MODELS)}")
        self.vehicle = vehicle
        self.model = model
        flex_tables, layout, self.discretisation = build_tables(vehicle, fixed_base=fixed_base)
        if not gravity:
            flex_tables.scalars[S_GRAVITY] = 0.0
        if not aerodynamics:
            flex_tables.scalars[S_KL] = flex_tables.scalars[S_KD] = 0.0
        if not centrifugal_stiffening:
            flex_tables.arm_kg[:] = 0.0
            flex_tables.blade_kg[:] = 0.0
        self._flex_tables = flex_tables
        self._rigid_tables = build_rigid_tables(vehicle, flex_tables)
        if model == "flexible":
            self.layout = layout
            self._model = MODEL_FLEXIBLE
            self._stiffness = structural_stiffness(flex_tables, layout)
            default = default_step_s(vehicle)
        else:
            self.layout = DofLayout(0, 0, 0)
            self._model = MODEL_RIGID
            self._stiffness = np.zeros((0, 0))
            default = RIGID_STEP_S
        self.step_s = float(step_s) if step_s is not None else default
        if not (self.step_s > 0.0 and math.isfinite(self.step_s)):
            raise ValueError(f"step_s must be positive, got {step_s!r}")
        self.corrections = int(corrections)
        self._actuator = actuator_parameters(vehicle)
        n = self.layout.total
        nq = self.layout.flexible_dofs
        self._x = np.zeros(7 + nq)
        self._x[3] = 1.0
        self._u = np.zeros(n)
        self._a = np.zeros(n)
        self._a_prev = np.zeros(n)
        self._rotor = np.zeros((4, 6))
        self._command = np.zeros(N_COMMANDS)
        self._work = (np.zeros((n, n)), np.zeros((n, n)), np.zeros((n, n)), np.zeros((n, n)))
        self._jac = workspace(self.layout)
        self._steps = 0
        self.time_s = 0.0
        self._names = body_names(self.layout)
        if on_ground and not fixed_base:
            self._rest_on_ground()
        self._initial_acceleration()

    # ------------------------------------------------------------------ set-up
    def set_state(
        self,
        *,
        position_ned_m: Sequence[float] | None = None,
        velocity_ned_m_s: Sequence[float] | None = None,
        attitude_wxyz: Sequence[float] | None = None,
        angular_velocity_frd_rad_s: Sequence[float] | None = None,
        modal_coords: Sequence[float] | None = None,
        modal_rates: Sequence[float] | None = None,
        rotor_speed_rad_s: Sequence[float] | None = None,
    ) -> None:
        """Overwrite parts of the state (tests, initial conditions); accelerations are made consistent."""
        nq = self.layout.flexible_dofs
        if position_ned_m is not None:
            self._x[0:3] = _vector(position_ned_m, 3, "position_ned_m")
        if attitude_wxyz is not None:
            quat = _vector(attitude_wxyz, 4, "attitude_wxyz")
            self._x[3:7] = quat / np.linalg.norm(quat)
        if modal_coords is not None:
            self._x[7:] = _vector(modal_coords, nq, "modal_coords")
        if velocity_ned_m_s is not None:
            self._u[0:3] = _vector(velocity_ned_m_s, 3, "velocity_ned_m_s")
        if angular_velocity_frd_rad_s is not None:
            self._u[3:6] = _vector(angular_velocity_frd_rad_s, 3, "angular_velocity_frd_rad_s")
        if modal_rates is not None:
            self._u[6:] = _vector(modal_rates, nq, "modal_rates")
        if rotor_speed_rad_s is not None:
            speeds = _vector(rotor_speed_rad_s, 4, "rotor_speed_rad_s")
            self._rotor[:, R_SPEED] = speeds
            self._rotor[:, 1] = 0.0
            self._command[:4] = speeds / self._actuator[0]
        self._initial_acceleration()

    def _evaluate(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n = self.layout.total
        mass, rhs = np.zeros((n, n)), np.zeros(n)
        kt, ct = np.zeros((n, n)), np.zeros((n, n))
        x, u = self._x, self._u
        assemble_model(
            self._model, self._flex_tables, self._rigid_tables,
            x[0:3], x[3:7], u[0:3], u[3:6], x[7:], u[6:], self._rotor, mass, rhs, kt, ct, self._jac,
        )
        return mass, rhs, kt

    def _initial_acceleration(self) -> None:
        """a_0 from M(r_0) a_0 = f(r_0, u_0): Newmark needs a consistent starting acceleration."""
        mass, rhs, _ = self._evaluate()
        a_body = np.linalg.solve(mass, rhs)
        att = np.empty((3, 3))
        quat_to_matrix(self._x[3:7], att)
        self._a[0:3] = att @ a_body[0:3]
        self._a[3:] = a_body[3:]
        self._a_prev[:] = self._a

    def _rest_on_ground(self) -> None:
        """Start on the landing gear: static sag of the flexible bodies under gravity, feet compressed by m g/(4k)."""
        gear = self.vehicle.landing_gear
        lowest = max(f[2] for f in gear.feet_m)
        n_down = sum(1 for f in gear.feet_m if abs(f[2] - lowest) < 1e-9)
        squeeze = self.vehicle.total_mass_kg * GRAVITY_M_S2 / (n_down * gear.stiffness_n_m)
        self._x[0:3] = (0.0, 0.0, -lowest + squeeze)
        nq = self.layout.flexible_dofs
        if nq == 0:
            return
        for _ in range(4):  # K q = Q_gravity(q): the coupling through the tip rotation is weak, a few passes do
            _, rhs, kt = self._evaluate()
            k = kt[6:, 6:]
            self._x[7:] += np.linalg.solve(k, rhs[6:])

    # ------------------------------------------------------------------ stepping
    def step(self, motors: Sequence[float], swivels: Sequence[float], dt: float) -> State:
        """Hold the commands (4 motors 0..1, swivels of rotors 1 and 3 -1..1) for ``dt`` seconds; return the state.

        ``dt`` must be a whole number of integration steps.
        """
        command = np.empty(N_COMMANDS)
        command[:4] = _vector(motors, 4, "motors")
        command[4:] = _vector(swivels, 2, "swivels")
        if np.any(command[:4] < 0.0) or np.any(command[:4] > 1.0):
            raise ValueError(f"motor commands must lie in [0, 1], got {_listing(command[:4])}")
        if np.any(np.abs(command[4:]) > 1.0):
            raise ValueError(f"swivel commands must lie in [-1, 1], got {_listing(command[4:])}")
        steps = round(dt / self.step_s)
        if steps < 1 or abs(steps * self.step_s - dt) > 1e-9 * max(1.0, dt):
            raise ValueError(f"dt = {dt} s is not a whole number of {self.step_s:.6g} s steps")
        self._command[:] = command
        before = (self._x.copy(), self._u.copy(), self._a.copy(), self._a_prev.copy(), self._rotor.copy(), self._steps)
        code, done = run_steps(
            self._model,
            self._flex_tables,
            self._rigid_tables,
            self._x,
            self._u,
            self._a,
            self._a_prev,
            self._rotor,
            self._command,
            self._actuator,
            self.step_s,
            steps,
            self.corrections,
            self._work,
            self._jac,
        )
        self._steps += done
        self.time_s = self._steps * self.step_s
        if code == NON_FINITE:
            raise SimulationError(f"non-finite state at t = {self.time_s + self.step_s:.6f} s"
                                  f"{self._most_deflected()}; last good state kept")
        if code == NOT_POSITIVE_DEFINITE:
            raise SimulationError(f"mass matrix lost positive definiteness at t = {self.time_s + self.step_s:.6f} s"
                                  f"{self._most_deflected()}; last good state kept")
        state = self.state
        if self._within_linear_range(state):  # the common case, without building the per-body list
            return state
        for body, deflection, limit in self._tip_deflections(state):
            if deflection > limit:  # the state is meaningless: back to the one before this call
                self._x[:], self._u[:], self._a[:], self._a_prev[:], self._rotor[:], self._steps = before
                self.time_s = self._steps * self.step_s
                raise SimulationError(
                    f"{body} tip deflection {deflection:.3f} m exceeds the linear-beam range ({limit:.3f} m) "
                    f"at t = {state.time_s:.6f} s; last good state kept (t = {self.time_s:.6f} s)"
                )
        return state

    def _within_linear_range(self, state: State) -> bool:
        """Every arm and blade tip within LINEAR_BEAM_LIMIT of its length (the quick test before the per-body one)."""
        arm_limit = LINEAR_BEAM_LIMIT * self.vehicle.arm.length_m
        blade_limit = LINEAR_BEAM_LIMIT * self.vehicle.blade.length_m
        return bool(np.abs(state.arm_tip_deflection_m).max(initial=0.0) <= arm_limit
                    and np.abs(state.blade_tip_deflection_m).max(initial=0.0) <= blade_limit)

    def _tip_deflections(self, state: State) -> list[tuple[str, float, float]]:
        """(body, largest tip deflection, linear-beam limit) of each arm and blade, arm1, blade1a, blade1b, arm2..."""
        arm = np.abs(state.arm_tip_deflection_m).max(axis=1)
        blade = np.abs(state.blade_tip_deflection_m).max(axis=2)
        arm_limit = LINEAR_BEAM_LIMIT * self.vehicle.arm.length_m
        blade_limit = LINEAR_BEAM_LIMIT * self.vehicle.blade.length_m
        bodies = []
        for j in range(4):
            bodies.append((f"arm{j + 1}", float(arm[j]), arm_limit))
            bodies += [(f"blade{j + 1}{tag}", float(blade[j, b]), blade_limit) for b, tag in enumerate("ab")]
        return bodies

    def _most_deflected(self) -> str:
        """", most deflected before: BODY (P % of its linear range)" for the flexible model; "" for the rigid one."""
        if not self.layout.flexible_dofs:
            return ""
        body, deflection, limit = max(self._tip_deflections(self.state), key=lambda b: b[1] / b[2])
        return f", most deflected before: {body} ({100.0 * deflection / limit:.0f} % of its linear-beam range)"

    # ------------------------------------------------------------------ reading
    @property
    def state(self) -> State:
        layout, disc = self.layout, self.discretisation
        x, u, a = self._x, self._u, self._a
        q = x[7:].copy()
        arm_tip = np.zeros((4, 2))
        blade_tip = np.zeros((4, 2, 2))
        for j in range(4):
            if layout.arm_modes:
                o, n = layout.arm(j) - 6, layout.arm_modes
                phi = disc.arm_table.phi_tip
                arm_tip[j] = (phi @ q[o : o + n], phi @ q[o + n : o + 2 * n])
            if layout.blade_modes:
                nl, nf = layout.blade_lag_modes, layout.blade_modes
                phi = disc.blade_table.phi_tip
                for b in range(2):
                    o = layout.blade(j, b) - 6
                    blade_tip[j, b] = (phi[:nl] @ q[o : o + nl], phi @ q[o + nl : o + nl + nf])
        speed = self._rotor[:, R_SPEED].copy()
        rotor = self.vehicle.rotor
        return State(
            time_s=self.time_s,
            position_ned_m=x[0:3].copy(),
            velocity_ned_m_s=u[0:3].copy(),
            acceleration_ned_m_s2=a[0:3].copy(),
            attitude_wxyz=x[3:7].copy(),
            angular_velocity_frd_rad_s=u[3:6].copy(),
            angular_acceleration_frd_rad_s2=a[3:6].copy(),
            modal_coords=q,
            modal_rates=u[6:].copy(),
            arm_tip_deflection_m=arm_tip,
            blade_tip_deflection_m=blade_tip,
            rotor_speed_rad_s=speed,
            rotor_azimuth_rad=self._rotor[:, R_AZIMUTH].copy(),
            swivel_rad=self._rotor[:, R_SWIVEL].copy(),
            rotor_thrust_n=rotor.lift_coefficient_n_s2 * speed**2,
            rotor_torque_nm=rotor.drag_coefficient_nm_s2 * speed**2,
        )

    @property
    def flexible_bodies(self) -> list[tuple[str, str, int, tuple[int, int]]]:
        """(name, kind, first coordinate index, modes in each of its two directions) of every flexible body."""
        return list(self._names)

    def energy(self) -> dict[str, float]:
        """Kinetic energy 1/2 u^T M u and elastic energy 1/2 q^T K q (structural K, paper eq. 25-26).

        Meant for the conservation checks with rotors stopped (then the kinetic energy is exactly 1/2 u^T M u)."""
        mass, _, _ = self._evaluate()
        u = self._u.copy()
        att = np.empty((3, 3))
        quat_to_matrix(self._x[3:7], att)
        u[0:3] = att.T @ u[0:3]
        q = self._x[7:]
        return {"kinetic": 0.5 * float(u @ mass @ u), "elastic": 0.5 * float(q @ self._stiffness @ q)}

    def momentum(self) -> tuple[np.ndarray, np.ndarray]:
        """Linear momentum and angular momentum about the inertial origin, NED (rotors stopped: M's points)."""
        mass, _, _ = self._evaluate()
        u = self._u.copy()
        att = np.empty((3, 3))
        quat_to_matrix(self._x[3:7], att)
        u[0:3] = att.T @ u[0:3]
        g = mass @ u  # generalised momenta in body components: [p_body, h_Oc_body, ...]
        p_ned = att @ g[0:3]
        h_ned = att @ g[3:6] + np.cross(self._x[0:3], p_ned)
        return p_ned, h_ned


def _vector(values: Sequence[float], length: int, name: str) -> np.ndarray:
    arr = np.asarray(values, dtype=float).reshape(-1)
    if arr.shape != (length,):
        raise ValueError(f"{name} must have {length} values, got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {_listing(arr)}")
    return arr


def _listing(values: np.ndarray) -> str:
    return "[" + ", ".join(f"{float(v):g}" for v in values) + "]"
