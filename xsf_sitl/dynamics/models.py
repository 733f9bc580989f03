"""The two vehicle models (Drake's Systems): what does not change in time, and the rules that use it.

A model is built from a :class:`~xsf_sitl.vehicle.Vehicle` and holds its kernel tables, its coordinate layout
(``structure.DofLayout``), its actuator parameters and its own integration step for an exchange period; it
assembles its equations of motion at a :class:`~xsf_sitl.dynamics.context.Context` and tells the integrator which
compiled kernel advances it (``steps_kernel``: the Newmark loop of ``integrator.newmark_steps`` specialised to the
model's assembly, so that it compiles and caches as one plain function).

``FlexibleModel``: the floating-frame flexible multibody model (``flexible.py``, paper section 2).
``RigidModel``: the Newton-Euler rigid body with the same mass properties, rotors and ground (``rigid.py``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .actuators import actuator_parameters
from .context import Context
from .flexible import R_AZIMUTH, R_SPEED, R_SWIVEL, assemble_flexible, workspace
from .integrator import block_arrow_iteration, newmark_steps
from .jit import kernel
from .kinematics import DeformedShapes, deformed_shapes
from .rigid import assemble_rigid, build_rigid_tables
from .rotation import quat_to_matrix
from .structure import (
    ROTORS,
    Discretisation,
    DofLayout,
    FlexibleTables,
    body_names,
    build_tables,
    discretise,
    retained_frequencies_hz,
    structural_stiffness,
)
from ..vehicle import Vehicle

RIGID_MAX_STEP_S = 0.001  # no structural modes to resolve: the rigid model's step is set by the motor and the ground


class Equations(NamedTuple):
    """The equations of motion at one state: M udot = f, with the tangent stiffness K_t and damping C_t of the
    iteration matrix (``integrator``); the translational unknown is A^T dv/dt (body components)."""

    mass: np.ndarray
    rhs: np.ndarray
    kt: np.ndarray
    ct: np.ndarray


class Workspace(NamedTuple):
    """Scratch of the integrator for one layout: M, K_t, C_t and S (n x n, zero outside the block arrow) and the
    assembly's own scratch (``flexible.workspace``)."""

    matrices: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    scratch: np.ndarray


@kernel
def flexible_steps(tables, blocks, x, u, a, a_prev, rotor, command, wind, aero, actuator, h, n_steps, n_corrections,
                   work, scratch):
    """``integrator.newmark_steps`` with the flexible assembly and the block-arrow solve."""
    return newmark_steps(assemble_flexible, block_arrow_iteration, tables, blocks, x, u, a, a_prev, rotor, command,
                         wind, aero, actuator, h, n_steps, n_corrections, work, scratch)


@kernel
def rigid_steps(tables, blocks, x, u, a, a_prev, rotor, command, wind, aero, actuator, h, n_steps, n_corrections,
                work, scratch):
    """``integrator.newmark_steps`` with the Newton-Euler assembly (its 6 x 6 system by the same solve)."""
    return newmark_steps(assemble_rigid, block_arrow_iteration, tables, blocks, x, u, a, a_prev, rotor, command,
                         wind, aero, actuator, h, n_steps, n_corrections, work, scratch)


class _Model:
    """What both models share: tables, layout, actuators, assembly at a context, the state read-outs."""

    name: str
    vehicle: Vehicle
    tables: NamedTuple
    layout: DofLayout
    flexible_tables: FlexibleTables  # the flexible model's tables (the rigid model's mass properties come from them)
    discretisation: Discretisation
    actuator: np.ndarray  # ``actuators.actuator_parameters``
    stiffness: np.ndarray
    steps_kernel: object  # compiled: (tables, blocks, x, u, a, a_prev, rotor, command, wind, aero, actuator, h, n,
    #                                  corrections, work, scratch) -> (code, steps done), ``integrator.newmark_steps``
    assemble_kernel: object  # compiled: (pos, quat, vel, omega, q, qd, rotor, wind, aero, tables, mass, rhs, kt, ct,
    #                                     scratch)
    steps_entry: object = None  # steps_kernel's compiled function for this model's argument types (``advance``)

    def _common(self, vehicle: Vehicle, fixed_base: bool, gravity: bool, aerodynamics: bool,
                centrifugal_stiffening: bool) -> None:
        if self.name in MODELS:  # (not a test's own model class) its kernels compiled in a child process on a fresh
            from .precompile import ensure_compiled  # cache before the tables' calibration runs one of them: the same

            ensure_compiled((self.name,))  # rounding as every later run (``precompile``)
        flex, layout, disc = build_tables(vehicle, fixed_base=fixed_base)
        changes = {}
        if not gravity:
            changes["gravity"] = 0.0
        if not aerodynamics:
            changes["aero"] = flex.aero._replace(density=0.0)
        if not centrifugal_stiffening:
            changes["arm_kg"] = np.zeros_like(flex.arm_kg)
            changes["blade_kg"] = np.zeros_like(flex.blade_kg)
        flex = flex._replace(**changes)
        self.vehicle = vehicle
        self.fixed_base = fixed_base
        self.flexible_tables = flex
        self.flexible_layout = layout
        self.discretisation = disc
        self.actuator = actuator_parameters(vehicle)
        self._tip_map: np.ndarray | None = None

    @property
    def blocks(self) -> tuple[int, int, int, int]:
        """The block-arrow sizes of the iteration matrix (``linalg.block_arrow_solve``): coordinates per rotor
        block, of its arm, of a blade's lag and of its flap direction (all 0 without flexible coordinates)."""
        lay = self.layout
        return lay.per_rotor, lay.arm_dofs, lay.blade_lag_modes, lay.blade_modes

    def new_context(self) -> Context:
        """At the origin, level, undeformed, at rest, rotors stopped, at t = 0."""
        return Context.at_rest(self.layout.flexible_dofs)

    def workspace(self) -> Workspace:
        n = self.layout.total
        return Workspace(tuple(np.zeros((n, n)) for _ in range(4)),
                         workspace(self.layout, self.flexible_tables.blade_r.shape[0]))

    def assemble(self, context: Context) -> Equations:
        """M, f, K_t and C_t at the context's state (fresh arrays)."""
        n = self.layout.total
        out = Equations(np.zeros((n, n)), np.zeros(n), np.zeros((n, n)), np.zeros((n, n)))
        x, u = context.x, context.u
        self.assemble_kernel(x[0:3], x[3:7], u[0:3], u[3:6], x[7:], u[6:], context.rotor, context.wind_ned_m_s,
                             context.aero, self.tables, *out,
                             workspace(self.layout, self.flexible_tables.blade_r.shape[0]))
        return out

    def tip_deflections(self, context: Context) -> tuple[np.ndarray, np.ndarray]:
        """Arm tips (4, 2) (lateral, vertical) and blade tips (4, nb, 2) (lag, flap), m (``State``): views of
        ``tip_map`` q."""
        tips = self.tip_map @ context.x[7:]
        return tips[:2 * ROTORS].reshape(ROTORS, 2), tips[2 * ROTORS:].reshape(ROTORS, self.layout.blades, 2)

    @property
    def tip_map(self) -> np.ndarray:
        """The matrix of the tip deflections in q (``_tip_map``), built on first use."""
        if self._tip_map is None:
            self._tip_map = _tip_map(self.layout, self.discretisation)
        return self._tip_map

    def deformed_shapes(self, context: Context, stations_per_beam: int = 8) -> DeformedShapes:
        """The deformed arms and blades and the rotor centres and axes at the context's state, by the flexible
        kinematic chain (``kinematics.deformed_shapes``; body FRD axes, relative to O_c, m).  The rigid model's
        shapes are the undeformed ones at its swivels and azimuths."""
        if stations_per_beam < 2:
            raise ValueError(f"stations_per_beam must be at least 2 (root and tip), got {stations_per_beam}")
        q = context.x[7:] if self.layout.flexible_dofs else np.zeros(self.flexible_layout.flexible_dofs)
        vehicle = self.vehicle
        hub = vehicle.blade.hub_radius_m
        return deformed_shapes(self.flexible_tables, self.flexible_layout, self.discretisation, q,
                               context.rotor[:, R_AZIMUTH], context.rotor[:, R_SWIVEL],
                               np.linspace(0.0, vehicle.arm_lengths_m, stations_per_beam, axis=-1),
                               np.linspace(hub, hub + vehicle.blade.length_m, stations_per_beam))

    def spin_momentum(self, context: Context) -> tuple[np.ndarray, np.ndarray]:
        """The share of the rotors' spin in the momenta, body axes: (sum m V, sum m s x V about O_c) over the
        spinning masses, V = psid n x (s - H) (each rotor's hub ring and blade quadrature points turning at its signed
        speed psid about its axis n through its centre H, deformed: ``deformed_shapes``).  The hub ring, centred on
        the axis, adds psid m_h rho^2 n to the angular momentum only.  The generalised momenta are M u plus these
        (the spin is prescribed, not a coordinate)."""
        T = self.flexible_tables
        q = context.x[7:] if self.layout.flexible_dofs else np.zeros(self.flexible_layout.flexible_dofs)
        shapes = deformed_shapes(T, self.flexible_layout, self.discretisation, q, context.rotor[:, R_AZIMUTH],
                                 context.rotor[:, R_SWIVEL], np.zeros(1), T.blade_r)
        psid = np.asarray(T.spin_sign) * context.rotor[:, R_SPEED]
        ring = float(np.sum(T.hub_m)) * self.vehicle.rotor.hub_radius_of_gyration_m**2
        linear, angular = np.zeros(3), np.zeros(3)
        masses = np.tile(T.blade_m, shapes.blades.shape[1])  # each blade's points, blade after blade
        for j in range(ROTORS):
            n, centre = shapes.rotor_axes[j], shapes.rotor_centres[j]
            points = shapes.blades[j].reshape(-1, 3)
            velocity = psid[j] * np.cross(n, points - centre)
            linear += masses @ velocity
            angular += masses @ np.cross(points, velocity) + psid[j] * ring * n
        return linear, angular

    @property
    def flexible_bodies(self) -> list[tuple[str, str, int, tuple[int, ...]]]:
        """(name, kind, first coordinate index, modes in each of its directions: ``structure.body_directions``) of every
        flexible body."""
        return body_names(self.layout)

    def body_velocity(self, context: Context) -> np.ndarray:
        """u with its translational part in body components (A^T v): the speeds M multiplies."""
        u = context.u.copy()
        att = np.empty((3, 3))
        quat_to_matrix(context.x[3:7], att)
        u[0:3] = att.T @ u[0:3]
        return u


def _tip_map(layout: DofLayout, disc: Discretisation) -> np.ndarray:
    """T with T q = the tip deflections (``_Model.tip_deflections``): rows 2j, 2j + 1 arm j's lateral and vertical
    tip (its tip shapes on that direction's coordinates), then blade (j, b)'s lag and flap tip, blade after blade
    (``2 * ROTORS + 2 * (j * nb + b)``).  No rows' columns for the rigid model (no coordinates): zeros."""
    nam, nl, nf, nb = layout.arm_modes, layout.blade_lag_modes, layout.blade_modes, layout.blades
    tip_map = np.zeros((2 * ROTORS * (1 + nb), layout.flexible_dofs))
    for j in range(ROTORS):
        for d in range(2 if nam else 0):  # (a direction without modes has no shape table)
            first = layout.arm(j) - 6 + d * nam
            tip_map[2 * j + d, first:first + nam] = disc.arms[j].table.phi_tip[:nam]
        for b in range(nb if nf else 0):
            o, row = layout.blade(j, b) - 6, 2 * ROTORS + 2 * (j * nb + b)
            tip_map[row, o:o + nl] = disc.blade_table.phi_tip[:nl]
            tip_map[row + 1, o + nl:o + nl + nf] = disc.blade_table.phi_tip[:nf]
    return tip_map


class FlexibleModel(_Model):
    """The floating-frame flexible multibody XSF (``flexible.py``; docs/model.md).

    ``fixed_base`` clamps the central body (a test stand); ``gravity``, ``aerodynamics`` and
    ``centrifugal_stiffening`` switch those terms off for validation runs.
    """

    name = "flexible"

    def __init__(self, vehicle: Vehicle, *, fixed_base: bool = False, gravity: bool = True,
                 aerodynamics: bool = True, centrifugal_stiffening: bool = True) -> None:
        self._common(vehicle, fixed_base, gravity, aerodynamics, centrifugal_stiffening)
        self.tables = self.flexible_tables
        self.layout = self.flexible_layout
        self.stiffness = structural_stiffness(self.tables, self.layout)
        self.steps_kernel = flexible_steps
        self.assemble_kernel = assemble_flexible

    def step_s(self, exchange_period_s: float) -> float:
        """Step that resolves every retained mode and the blade azimuth, dividing the exchange period evenly.

        h <= T_min / steps_per_period, T_min the period of the highest retained mode at the maximum rotor speed (or
        at rest, whichever is higher), and h <= max_azimuth_step / w_max; then h = exchange / ceil(exchange / h).
        The vehicle's ``numerics.step_s``, if set, is taken as it is.
        """
        vehicle = self.vehicle
        num = vehicle.numerics
        if num.step_s > 0.0:
            return num.step_s
        f_max = 0.0
        disc = discretise(vehicle)
        for speed in (0.0, vehicle.rotor.max_speed_rad_s):
            for arm in range(len(disc.arms)):
                for freqs in retained_frequencies_hz(vehicle, speed, disc, arm).values():
                    if freqs:
                        f_max = max(f_max, max(freqs))
        h = math.radians(num.max_azimuth_step_deg) / vehicle.rotor.max_speed_rad_s
        if f_max > 0.0:
            h = min(h, 1.0 / (f_max * num.steps_per_period))
        return exchange_period_s / math.ceil(exchange_period_s / h - 1e-9)


class RigidModel(_Model):
    """The Newton-Euler rigid XSF (``rigid.py``), with the flexible model's undeformed mass properties.

    ``fixed_base``, ``gravity`` and ``aerodynamics`` as for :class:`FlexibleModel`.
    """

    name = "rigid"

    def __init__(self, vehicle: Vehicle, *, fixed_base: bool = False, gravity: bool = True,
                 aerodynamics: bool = True) -> None:
        self._common(vehicle, fixed_base, gravity, aerodynamics, True)
        self.tables = build_rigid_tables(vehicle, self.flexible_tables)
        self.layout = DofLayout(0, 0, 0, blades=vehicle.rotor.blades)
        self.stiffness = np.zeros((0, 0))
        self.steps_kernel = rigid_steps
        self.assemble_kernel = assemble_rigid

    def step_s(self, exchange_period_s: float) -> float:
        """The largest step of at most RIGID_MAX_STEP_S that divides the exchange period evenly."""
        return exchange_period_s / math.ceil(exchange_period_s / RIGID_MAX_STEP_S - 1e-9)


Model = FlexibleModel | RigidModel
MODELS = {"flexible": FlexibleModel, "rigid": RigidModel}
