"""The simulation API: actuator commands and a time span in, the full state of the XSF out.

    sim = Simulation(load_vehicle("vehicles/xsf.toml"), model="flexible")
    state = sim.step(motors=[0.55] * 4, swivels=[0.0, 0.0], dt=0.004)

This is the only way the MAVLink endpoint, the autopilot side and the recorder touch the physics: they write
commands and read :class:`State`.  The model (``flexible.py`` or ``rigid.py``) is separate from this loop.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .actuators import A_MAX_SPEED
from .aero import AIR_INFLOW, AIR_TARGET, AIR_THRUST, AIR_TORQUE
from .flexible import R_AZIMUTH, R_SPEED, R_SPEED_DOT, R_SWIVEL
from .integrator import NON_FINITE, NOT_POSITIVE_DEFINITE, advance
from .kinematics import DeformedShapes
from .models import MODELS, Model
from .rotation import euler_from_quat, quat_to_matrix
from .structure import BLADE_TAGS
from .wind import WindModel
from ..vehicle import GRAVITY_M_S2, Vehicle
from ..wire.hil import EXCHANGE_PERIOD_S

LINEAR_BEAM_LIMIT = 0.25  # tip deflection / length beyond which the linear beam model is only qualitative
AIR_START_CLEARANCE_M = 1.0  # ``on_ground=False``: the lowest foot this far above the ground


class SimulationError(RuntimeError):
    """The integration cannot go on (non-finite state, a mass matrix no longer positive definite, or a deflection
    beyond the linear range with ``stop_outside_linear_range``); the last good state is kept in
    ``Simulation.state``."""


class LinearRangeWarning(RuntimeWarning):
    """A tip left the linear-beam range (``LINEAR_BEAM_LIMIT``); issued once per :class:`Simulation`, which goes on
    and counts the time spent outside (``Simulation.linear_range``)."""


@dataclass(frozen=True)
class LinearRangeReport:
    """How far a run went beyond the linear-beam range (a tip deflection above ``LINEAR_BEAM_LIMIT`` of its length).

    ``time_outside_s``: simulated time of the ``step`` calls that ended with some tip outside the range (counted
    per call, i.e. per exchange period); ``worst_ratio``: the largest tip deflection / length seen at the end of any
    call (also when within the range); ``worst_body``: the arm or blade it belongs to ("arm2", "blade3b"; "" for the
    rigid model); ``first_exceeded_s``: when the range was first left, None if never.
    """

    time_outside_s: float
    worst_ratio: float
    worst_body: str
    first_exceeded_s: float | None

    @property
    def exceeded(self) -> bool:
        return self.first_exceeded_s is not None

    def text(self) -> str:
        """One line for a summary: "within the linear-beam range" or the counts."""
        if not self.exceeded:
            return "within the linear-beam range"
        return (f"outside the linear-beam range for {self.time_outside_s:.3f} s from t = {self.first_exceeded_s:.3f} "
                f"s; worst {self.worst_body} at {self.worst_ratio:.2f} of its length (range {LINEAR_BEAM_LIMIT:g})")


@dataclass(frozen=True)
class State:
    """Full state of the vehicle at ``time_s``.  SI units; inertial frame NED at home, body frame FRD.

    Arm tip deflections are (lateral, vertical) in the arm's axes (x along the arm, z down); blade tip deflections
    (lag, flap) in the blade's axes (lag towards increasing azimuth, flap along the rotor axis, down when not
    swivelled).  Rotors are indexed 0..3 for the XSF's rotors 1..4.  ``wind_ned_m_s``: the air's velocity at the
    centre body at ``time_s`` (NED, m/s; the wind model's value, held over the next step; zeros without wind).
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
    blade_tip_deflection_m: np.ndarray  # (4, blades, 2)
    rotor_speed_rad_s: np.ndarray
    rotor_azimuth_rad: np.ndarray
    swivel_rad: np.ndarray
    rotor_thrust_n: np.ndarray  # (4,) aerodynamic thrust applied, N (along -axis: up when level)
    rotor_torque_nm: np.ndarray  # (4,) aerodynamic torque against the spin, N m
    rotor_inflow_m_s: np.ndarray  # (4,) induced velocity, m/s, positive through the disc (down when level)
    wind_ned_m_s: np.ndarray = field(default_factory=lambda: np.zeros(3))  # the air's velocity at O_c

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
    """Steps one vehicle model with fixed-step Newmark (``integrator.advance``); see ``docs/model.md``.

    A thin loop around a model (``system``: :class:`~xsf_sitl.dynamics.models.FlexibleModel` or
    :class:`~xsf_sitl.dynamics.models.RigidModel`) and its :class:`~xsf_sitl.dynamics.context.Context`
    (``context``), as Drake's Simulator around its System and Context.

    ``model``: "flexible" (floating-frame flexible multibody model), "rigid" (Newton-Euler), or a model object
    built by the caller.  ``step_s``: the integration step (default: the model's own step for
    ``exchange_period_s``, ``model.step_s``).  ``fixed_base`` clamps the central body in place (a test stand).
    ``on_ground``: start resting on the landing gear with the arms sagging under their weight (else in the air,
    undeformed, at rest in free fall with its lowest foot ``AIR_START_CLEARANCE_M`` above the ground, north and east
    at the origin).  ``gravity``, ``aerodynamics`` and ``centrifugal_stiffening`` switch those terms off
    for validation runs (with a model name only); ``corrections`` is the number of Newton corrections per step
    (docs/model.md, "Time integration").  ``wind``: the air's velocity (``wind.WindModel``; None: still air, nothing
    computed), sampled at the centre body when the simulation is built and at the end of every ``step`` call, so
    ``context.wind_ned_m_s`` always holds the wind at the context's own time: each call holds the value of its
    start over its integration steps (zero-order hold at the exchange period).  Beyond the linear-beam range (a tip
    deflection above ``LINEAR_BEAM_LIMIT`` of its length) the run goes on, warns once (:class:`LinearRangeWarning`)
    and counts it (``linear_range``); ``stop_outside_linear_range`` makes it a :class:`SimulationError` instead.
    """

    def __init__(
        self,
        vehicle: Vehicle,
        model: str | Model = "flexible",
        step_s: float | None = None,
        *,
        exchange_period_s: float = EXCHANGE_PERIOD_S,
        fixed_base: bool = False,
        on_ground: bool = True,
        gravity: bool = True,
        aerodynamics: bool = True,
        centrifugal_stiffening: bool = True,
        corrections: int = 1,
        wind: WindModel | None = None,
        stop_outside_linear_range: bool = False,
    ) -> None:
        if isinstance(model, str):
            if model not in MODELS:
                raise ValueError(f"unknown model {model!r}: choose one of {', '.join(MODELS)}")
            options = {"fixed_base": fixed_base, "gravity": gravity, "aerodynamics": aerodynamics}
            if model == "flexible":
                options["centrifugal_stiffening"] = centrifugal_stiffening
            system = MODELS[model](vehicle, **options)
        else:
            if not (gravity and aerodynamics and centrifugal_stiffening) or fixed_base:
                raise ValueError("fixed_base, gravity, aerodynamics and centrifugal_stiffening are options of a "
                                 "model built here: build the model object with them instead")
            if model.vehicle is not vehicle:
                raise ValueError("the model was built from another vehicle")
            system = model
        self.vehicle = vehicle
        self._swivels = len(vehicle.swivelling_rotors)  # swivel commands per step
        self.system = system
        self.model = system.name
        self.layout = system.layout
        self.discretisation = system.discretisation
        if step_s is None:
            if not (exchange_period_s > 0.0 and math.isfinite(exchange_period_s)):
                raise ValueError(f"exchange_period_s must be positive, got {exchange_period_s!r}")
            step_s = system.step_s(exchange_period_s)
        self.step_s = float(step_s)
        if not (self.step_s > 0.0 and math.isfinite(self.step_s)):
            raise ValueError(f"step_s must be positive, got {step_s!r}")
        self.corrections = int(corrections)
        self.wind = wind
        self.stop_outside_linear_range = bool(stop_outside_linear_range)
        self._outside_s = 0.0
        self._worst = (0.0, "")  # (tip deflection / length, body)
        lengths = [length for length in self.vehicle.arm_lengths_m for _ in range(2)]
        lengths += [self.vehicle.blade.length_m] * (system.tip_map.shape[0] - len(lengths))
        # each tip deflection over its body's length (``models.tip_map`` rows): the linear-range check's ratios
        self._tip_ratio_map = system.tip_map / np.array(lengths)[:, None]
        self._first_exceeded_s: float | None = None
        self.context = system.new_context()
        self._workspace = system.workspace()
        if on_ground and not system.fixed_base:
            self._rest_on_ground()
        else:
            self.context.x[2] = -(max(f[2] for f in vehicle.landing_gear.feet_m) + AIR_START_CLEARANCE_M)
        if wind is not None:
            self._sample_wind()
        self._initial_acceleration()
        advance(system, self.context, self.step_s, 0, self.corrections, self._workspace)  # compiles the step kernel
        # here (numba's first run, or a load from its cache), not in the first step an autopilot waits on

    @property
    def time_s(self) -> float:
        return self.context.time_s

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
        c = self.context
        if position_ned_m is not None:
            c.x[0:3] = _vector(position_ned_m, 3, "position_ned_m")
        if attitude_wxyz is not None:
            quat = _vector(attitude_wxyz, 4, "attitude_wxyz")
            c.x[3:7] = quat / np.linalg.norm(quat)
        if modal_coords is not None:
            c.x[7:] = _vector(modal_coords, nq, "modal_coords")
        if velocity_ned_m_s is not None:
            c.u[0:3] = _vector(velocity_ned_m_s, 3, "velocity_ned_m_s")
        if angular_velocity_frd_rad_s is not None:
            c.u[3:6] = _vector(angular_velocity_frd_rad_s, 3, "angular_velocity_frd_rad_s")
        if modal_rates is not None:
            c.u[6:] = _vector(modal_rates, nq, "modal_rates")
        if rotor_speed_rad_s is not None:
            speeds = _vector(rotor_speed_rad_s, 4, "rotor_speed_rad_s")
            c.rotor[:, R_SPEED] = speeds
            c.rotor[:, R_SPEED_DOT] = 0.0
            c.command[:4] = speeds / self.system.actuator[A_MAX_SPEED]
            self._settle_inflow()
        self._initial_acceleration()

    def _settle_inflow(self, passes: int = 30) -> None:
        """Each rotor's induced inflow at its quasi-steady value for the current state (fixed point of the
        momentum balance and the blade loads: ``passes`` assemblies; it contracts by about 0.3 per pass in hover)."""
        aero = self.context.aero
        for _ in range(passes):
            self.system.assemble(self.context)
            aero[:, AIR_INFLOW] = aero[:, AIR_TARGET]

    def _initial_acceleration(self) -> None:
        """a_0 from M(r_0) a_0 = f(r_0, u_0): Newmark needs a consistent starting acceleration."""
        c = self.context
        eq = self.system.assemble(c)
        a_body = np.linalg.solve(eq.mass, eq.rhs)
        att = np.empty((3, 3))
        quat_to_matrix(c.x[3:7], att)
        c.a[0:3] = att @ a_body[0:3]
        c.a[3:] = a_body[3:]
        c.a_prev[:] = c.a

    def _rest_on_ground(self) -> None:
        """Start on the landing gear: static sag of the flexible bodies under gravity, feet compressed by m g/(4k)."""
        gear = self.vehicle.landing_gear
        lowest = max(f[2] for f in gear.feet_m)
        n_down = sum(1 for f in gear.feet_m if abs(f[2] - lowest) < 1e-9)
        squeeze = self.vehicle.total_mass_kg * GRAVITY_M_S2 / (n_down * gear.stiffness_n_m)
        c = self.context
        c.x[0:3] = (0.0, 0.0, -lowest + squeeze)
        if self.layout.flexible_dofs == 0:
            return
        for _ in range(4):  # K q = Q_gravity(q): the coupling through the tip rotation is weak, a few passes do
            eq = self.system.assemble(c)
            c.x[7:] += np.linalg.solve(eq.kt[6:, 6:], eq.rhs[6:])

    # ------------------------------------------------------------------ stepping
    def step(self, motors: Sequence[float], swivels: Sequence[float], dt: float) -> State:
        """Hold the commands (4 motors 0..1, one swivel -1..1 per ``vehicle.swivelling_rotors``: the XSF's rotors 1
        and 3) for ``dt`` seconds; return the state.

        ``dt`` must be a whole number of integration steps.
        """
        command = _floats(motors, 4, "motors") + _floats(swivels, self._swivels, "swivels")
        if min(command[:4]) < 0.0 or max(command[:4]) > 1.0:  # (plain floats: numpy's reductions on 4 values
            # cost more than the rest of a step call)
            raise ValueError(f"motor commands must lie in [0, 1], got {_listing(command[:4])}")
        if max((abs(c) for c in command[4:]), default=0.0) > 1.0:
            raise ValueError(f"swivel commands must lie in [-1, 1], got {_listing(command[4:])}")
        steps = round(dt / self.step_s)
        if steps < 1 or abs(steps * self.step_s - dt) > 1e-9 * max(1.0, dt):
            raise ValueError(f"dt = {dt} s is not a whole number of {self.step_s:.6g} s steps")
        self.context.command[:len(command)] = command
        before = self.context.copy() if self.stop_outside_linear_range else None
        code = advance(self.system, self.context, self.step_s, steps, self.corrections, self._workspace)
        if code == NON_FINITE:
            raise SimulationError(f"non-finite state at t = {self.time_s + self.step_s:.6f} s"
                                  f"{self._most_deflected()}; last good state kept")
        if code == NOT_POSITIVE_DEFINITE:
            raise SimulationError(f"mass matrix lost positive definiteness at t = {self.time_s + self.step_s:.6f} s"
                                  f"{self._most_deflected()}; last good state kept")
        if self.wind is not None:  # the wind at the new time and place: what the next step holds
            self._sample_wind()
        state = self.state
        if not self.layout.flexible_dofs:
            return state
        ratio = float(np.max(np.abs(self._tip_ratio_map @ self.context.x[7:])))
        if ratio <= self._worst[0] and ratio <= LINEAR_BEAM_LIMIT:  # the common case, without the per-body list
            return state
        body, deflection, limit = max(self._tip_deflections(state), key=lambda b: b[1] / b[2])
        self._worst = max(self._worst, (ratio, body))
        if ratio <= LINEAR_BEAM_LIMIT:
            return state
        if self.stop_outside_linear_range:  # back to the state before this call
            self.context.restore(before)
            raise SimulationError(
                f"{body} tip deflection {deflection:.3f} m exceeds the linear-beam range ({limit:.3f} m) "
                f"at t = {state.time_s:.6f} s; last good state kept (t = {self.time_s:.6f} s)"
            )
        self._outside_s += dt
        if self._first_exceeded_s is None:
            self._first_exceeded_s = state.time_s
            warnings.warn(
                f"{body} tip deflection {deflection:.3f} m exceeds the linear-beam range ({limit:.3f} m) at "
                f"t = {state.time_s:.3f} s: going on, the deformation is only qualitative while outside (time outside "
                "counted in the summary; reported once)",
                LinearRangeWarning, stacklevel=2)
        return state

    def _sample_wind(self) -> None:
        """The wind model's air velocity at the context's time, position and velocity into the context."""
        c = self.context
        c.wind_ned_m_s[:] = self.wind.air_velocity_ned(c.time_s, c.x[0:3], c.u[0:3])

    @property
    def linear_range(self) -> LinearRangeReport:
        """The run so far against the linear-beam range (``LinearRangeReport``)."""
        ratio, body = self._worst
        return LinearRangeReport(time_outside_s=self._outside_s, worst_ratio=ratio, worst_body=body,
                                 first_exceeded_s=self._first_exceeded_s)

    def _tip_deflections(self, state: State) -> list[tuple[str, float, float]]:
        """(body, largest tip deflection, linear-beam limit) of each arm and blade, arm1, blade1a, blade1b(, blade1c), arm2..."""
        arm = np.abs(state.arm_tip_deflection_m).max(axis=1)
        blade = np.abs(state.blade_tip_deflection_m).max(axis=2)
        blade_limit = LINEAR_BEAM_LIMIT * self.vehicle.blade.length_m
        bodies = []
        for j, length in enumerate(self.vehicle.arm_lengths_m):
            bodies.append((f"arm{j + 1}", float(arm[j]), LINEAR_BEAM_LIMIT * length))
            bodies += [(f"blade{j + 1}{BLADE_TAGS[b]}", float(blade[j, b]), blade_limit) for b in range(blade.shape[1])]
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
        """The context's state, in arrays of its own (views of one copy per context array)."""
        c = self.context
        x, u, a = c.x.copy(), c.u.copy(), c.a.copy()
        rotor, aero = c.rotor.T.copy(), c.aero.T.copy()  # a row per column of the context's (4, k) arrays
        arm_tip, blade_tip = self.system.tip_deflections(c)
        return State(
            time_s=c.time_s,
            position_ned_m=x[0:3],
            velocity_ned_m_s=u[0:3],
            acceleration_ned_m_s2=a[0:3],
            attitude_wxyz=x[3:7],
            angular_velocity_frd_rad_s=u[3:6],
            angular_acceleration_frd_rad_s2=a[3:6],
            modal_coords=x[7:],
            modal_rates=u[6:],
            arm_tip_deflection_m=arm_tip,
            blade_tip_deflection_m=blade_tip,
            rotor_speed_rad_s=rotor[R_SPEED],
            rotor_azimuth_rad=rotor[R_AZIMUTH],
            swivel_rad=rotor[R_SWIVEL],
            rotor_thrust_n=aero[AIR_THRUST],
            rotor_torque_nm=aero[AIR_TORQUE],
            rotor_inflow_m_s=aero[AIR_INFLOW],
            wind_ned_m_s=c.wind_ned_m_s.copy(),
        )

    @property
    def flexible_bodies(self) -> list[tuple[str, str, int, tuple[int, ...]]]:
        """(name, kind, first coordinate index, modes in each of its directions) of every flexible body."""
        return self.system.flexible_bodies

    def deformed_shapes(self, stations_per_beam: int = 8) -> DeformedShapes:
        """The current deformed arms, blades, rotor centres and axes (``models.FlexibleModel.deformed_shapes``)."""
        return self.system.deformed_shapes(self.context, stations_per_beam)

    def energy(self) -> dict[str, float]:
        """Kinetic energy 1/2 u^T M u and elastic energy 1/2 q^T K q (structural K, paper eq. 25-26).

        Meant for the conservation checks with rotors stopped (then the kinetic energy is exactly 1/2 u^T M u)."""
        mass = self.system.assemble(self.context).mass
        u = self.system.body_velocity(self.context)
        q = self.context.x[7:]
        return {"kinetic": 0.5 * float(u @ mass @ u), "elastic": 0.5 * float(q @ self.system.stiffness @ q)}

    def momentum(self) -> tuple[np.ndarray, np.ndarray]:
        """Linear momentum and angular momentum about the inertial origin, NED: M u and the rotors' spin
        (``Model.spin_momentum``; the swivels' rates are left out: a test of conservation holds them still)."""
        mass = self.system.assemble(self.context).mass
        u = self.system.body_velocity(self.context)
        att = np.empty((3, 3))
        quat_to_matrix(self.context.x[3:7], att)
        g = mass @ u  # generalised momenta in body components: [p_body, h_Oc_body, ...]
        spin_p, spin_h = self.system.spin_momentum(self.context)
        p_ned = att @ (g[0:3] + spin_p)
        h_ned = att @ (g[3:6] + spin_h) + np.cross(self.context.x[0:3], p_ned)
        return p_ned, h_ned


def _vector(values: Sequence[float], length: int, name: str) -> np.ndarray:
    arr = np.asarray(values, dtype=float).reshape(-1)
    if arr.shape != (length,):
        raise ValueError(f"{name} must have {length} values, got {arr.shape[0]}")
    if not all(map(math.isfinite, arr.tolist())):
        raise ValueError(f"{name} must be finite, got {_listing(arr)}")
    return arr


def _floats(values: Sequence[float], length: int, name: str) -> list[float]:
    """``_vector(values, length, name)`` as a list of floats, without numpy for a list or tuple of numbers (the
    commands of every step call)."""
    if isinstance(values, (list, tuple)) and len(values) == length:
        try:
            out = [float(v) for v in values]
        except TypeError:  # nested sequences: _vector's rules
            out = None
        if out is not None and all(map(math.isfinite, out)):
            return out
    return _vector(values, length, name).tolist()


def _listing(values: np.ndarray) -> str:
    return "[" + ", ".join(f"{float(v):g}" for v in values) + "]"
