"""The discretised XSF: from a :class:`~xsf_sitl.vehicle.Vehicle` to the tables the dynamics kernels read.

Rayleigh-Ritz (paper eq. 14-18): every arm and blade deflects in two bending directions,
u(x, t) = sum_n phi_n(x) q_n(t), with the component modes of ``beam.py`` as shape functions (arm: clamped with
everything at its tip as tip mass and rotary inertia; blade: clamped-free).  The modal integrals are evaluated once,
here, by Gauss quadrature: the mass of each quadrature point (w_i rho A), the mode shapes and slopes at the points
and at the tip, the modal stiffness EI int phi'' phi'' and the centrifugal-stiffening matrix per unit rate squared.
The kernels then sum Kane's terms over these points (docs/model.md, "Mass matrix").

Generalised coordinates, in this order (``DofLayout``):
  [0:3]  translation of O_c, inertial NED   (the kernel solves for A_c^T d/dt v_NED, body components)
  [3:6]  rotation of the central body        (body angular velocity omega_c, FRD)
  then for rotor j = 1..4: arm j [lateral modes, vertical modes, torsion], blade ja [lag, flap], blade jb [lag, flap]
  (and blade jc [lag, flap] on a three-blade rotor: ``Rotor.blades``).
The blade may retain fewer lag than flap modes (``Blade.lag_modes``): the lag coordinates are then the first of the
same clamped-free shapes, and every blade table below is sized for the flap count.  The arm's torsion coordinate
(``Arm.torsion_modes`` = 1) is the twist of its tip section about the arm axis, theta_x(x) = (x / L) q_t: the first
torsion mode of a light tube carrying the tip's inertia (``torsion_tables``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .beam import (
    ModalTable,
    component_frequencies,
    geometric_stiffness_per_rate2,
    modal_mass,
    modal_stiffness,
    modal_table,
    mode_shapes,
)
from ..vehicle import GRAVITY_M_S2, Vehicle

ARM_DIRECTIONS = ("lateral", "vertical")  # bending
ARM_TORSION = "torsion"
BLADE_DIRECTIONS = ("lag", "flap")
ROTORS = 4  # arms, each with one rotor
BLADE_TAGS = "abc"  # blade b of rotor j is "blade{j+1}{BLADE_TAGS[b]}", from blade a in the sense of rotation
HUB_RING_POINTS = 4  # the spinning hub as 4 equal masses on a ring: isotropic in its plane


class Field(NamedTuple):
    """One entry of a kernel table: its name, shape (symbols: Na arm and Nb blade quadrature points, nam arm modes,
    nbm blade flap modes, Ns stator and Nh hub points, Nf feet, Np other contact points; "" for a float, "int" for
    an integer, or the name of a nested table), units and meaning."""

    name: str
    shape: str
    units: str
    meaning: str


def table_type(name: str, fields: tuple[Field, ...], doc: str, module: str = __name__) -> type:
    """The NamedTuple the kernels read, one member per declared field (arrays, or floats for shape "").

    ``module``: the module that binds it to ``name``, so that pickle finds the class by reference: numba's cache
    index keys each compiled kernel on its argument types, and a class pickled by value is a new class in every
    process, which no cached kernel matches (the kernel would compile again in every run)."""
    kinds = {"": float, "int": int}
    cls = NamedTuple(name, [(f.name, kinds.get(f.shape, np.ndarray if f.shape.startswith("(") else tuple))
                            for f in fields])
    cls.__module__ = module
    lines = [f"    {f.name} {f.shape or 'scalar'} [{f.units}]: {f.meaning}" for f in fields]
    cls.__doc__ = doc + "\n\n" + "\n".join(lines)
    return cls


def _flat_length(field: Field) -> int:
    return math.prod(int(n) for n in field.shape.strip("()").split(",") if n.strip()) if field.shape else 1


def flat_offsets(fields: tuple[Field, ...]) -> tuple[int, ...]:
    """The first index of each field in one flat vector of the fields in declared order (fixed numeric shapes)."""
    offsets, at = [], 0
    for f in fields:
        offsets.append(at)
        at += _flat_length(f)
    return tuple(offsets)


def flat_size(fields: tuple[Field, ...]) -> int:
    """The length of that flat vector."""
    return sum(_flat_length(f) for f in fields)


GROUND_FIELDS = (
    Field("feet", "(Nf, 3)", "m", "landing-gear feet, body axes"),
    Field("airframe", "(Np, 3)", "m",
          "the other contact points (arm tips, rotor disc rims, body top: ``Vehicle.contact_points_m``), undeformed, "
          "body axes"),
    Field("stiffness", "", "N/m", "normal stiffness of a contact point"),
    Field("damping", "", "N s/m", "normal damping of a contact point"),
    Field("friction", "", "-", "Coulomb friction coefficient"),
    Field("friction_speed", "", "m/s", "regularisation speed of the friction (``ground.py``)"),
)
GroundTables = table_type("GroundTables", GROUND_FIELDS, "The landing gear and the airframe's other contact "
                          "points on the ground plane (``ground.py``).")

AERO_FIELDS = (
    Field("density", "", "kg/m^3", "air density (0 switches the aerodynamics off)"),
    Field("lift_slope", "", "1/rad", "section lift-curve slope a"),
    Field("zero_lift_angle", "", "rad", "section zero-lift angle alpha_0"),
    Field("stall_angle", "", "rad", "|alpha - alpha_0| where the attached polar ends"),
    Field("stall_blend", "", "rad", "width of the blend into the flat plate"),
    Field("profile_drag", "", "-", "section profile drag C_d0 (calibrated, ``aero.calibrate``)"),
    Field("chord", "", "m", "blade chord"),
    Field("radius", "", "m", "rotor tip radius R"),
    Field("disc_area", "", "m^2", "pi R^2"),
    Field("blades", "", "-", "blades per rotor"),
    Field("ground_min_height", "", "m", "lowest rotor height the ground effect is evaluated at"),
    Field("station_r", "(Nb,)", "m", "blade-element stations: the blade quadrature points' radii"),
    Field("station_dr", "(Nb,)", "m", "span of each station (the Gauss weight)"),
    Field("station_pitch", "(Nb,)", "rad", "pitch at each station: calibrated collective + linear twist"),
    Field("body_drag_area", "(3,)", "m^2", "C_D A of the central body and arms along body x, y, z"),
)
AeroTables = table_type("AeroTables", AERO_FIELDS, "Rotor and body aerodynamics (``aero.py``).")

FLEXIBLE_FIELDS = (
    Field("arm_frame", "(4, 3, 3)", "-", "columns: arm x (along the arm), y, z (down) in body axes"),
    Field("arm_root", "(4, 3)", "m", "root of arm j in body axes"),
    Field("spin_sign", "(4,)", "-", "+1 clockwise seen from above (positive about +z_c)"),
    Field("arm_x", "(4, Na)", "m", "quadrature abscissae along arm j, from the root"),
    Field("arm_m", "(4, Na)", "kg", "mass of each quadrature point of arm j"),
    Field("arm_phi", "(4, nam, Na)", "-", "arm j's mode shapes at its points"),
    Field("arm_phi_tip", "(4, nam)", "-", "arm j's mode shapes at its tip"),
    Field("arm_dphi_tip", "(4, nam)", "1/m", "arm j's mode slopes at its tip"),
    Field("arm_k", "(4, nam, nam)", "N/m", "arm j's modal stiffness, same both directions (round tube)"),
    Field("arm_kg", "(4, nam, nam)", "kg", "arm j's centrifugal stiffening per (rad/s)^2"),
    Field("arm_c", "(4, 2, nam, nam)", "N s/m", "arm j's modal damping [lateral, vertical]"),
    Field("arm_torsion_k", "(4,)", "N m/rad", "arm j's torsion stiffness GJ / L of the tip twist (``torsion_tables``)"),
    Field("arm_torsion_c", "(4,)", "N m s/rad", "its damping 2 zeta sqrt(GJ / L I_t)"),
    Field("arm_mphi", "(4, nam)", "kg", "sum_i m_i phi_k(x_i) over arm j's quadrature points (not the tip)"),
    Field("arm_mphiphi", "(4, nam, nam)", "kg", "sum_i m_i phi_k phi_l over arm j's quadrature points"),
    Field("arm_mxphi", "(4, nam)", "kg m", "sum_i m_i x_i phi_k(x_i) of arm j"),
    Field("arm_sums", "(4, 3)", "kg, kg m, kg m^2", "sum_i m_i, sum_i m_i x_i, sum_i m_i x_i^2 of arm j (x from the root)"),
    Field("stator_offset", "(Ns, 3)", "m", "non-spinning tip masses, arm axes, relative to the arm tip"),
    Field("stator_m", "(Ns,)", "kg", "their masses"),
    Field("hub_offset", "(Nh, 3)", "m", "spinning hub masses in the rotor plane, relative to the rotor centre"),
    Field("hub_m", "(Nh,)", "kg", "their masses"),
    Field("stator_moments", "(10,)", "kg, kg m, kg m^2", "of the stator cloud, arm axes: ``cloud_moments``"),
    Field("hub_moments", "(10,)", "kg, kg m, kg m^2",
          "of the hub ring, rotor-plane axes: ``cloud_moments`` (centroid on the axis)"),
    Field("blade_r", "(Nb,)", "m", "distance of each blade quadrature point from the rotor axis"),
    Field("blade_m", "(Nb,)", "kg", "mass of each blade quadrature point"),
    Field("blade_phi", "(nbm, Nb)", "-", "blade mode shapes at the points"),
    Field("blade_k", "(2, nbm, nbm)", "N/m", "modal stiffness [lag, flap]"),
    Field("blade_kg", "(nbm, nbm)", "kg", "centrifugal stiffening per (rad/s)^2"),
    Field("blade_c", "(2, nbm, nbm)", "N s/m", "modal damping [lag, flap]"),
    Field("blade_mphi", "(nbm,)", "kg", "sum_i m_i phi_k(r_i) over the blade points"),
    Field("blade_mphiphi", "(nbm, nbm)", "kg", "sum_i m_i phi_k phi_l over the blade points: the modal mass"),
    Field("blade_mxphi", "(nbm,)", "kg m", "sum_i m_i r_i phi_k(r_i)"),
    Field("blade_sums", "(3,)", "kg, kg m, kg m^2", "sum_i m_i, sum_i m_i r_i, sum_i m_i r_i^2 (r from the axis)"),
    Field("rotor_static_imbalance_kg_m", "(4, 2)", "kg m",
          "static imbalance of rotor j, sum m rho over its heavy spots, in its plane's axes turning with blade a "
          "(x along blade a, y = z x x, z the rotor axis): ``rotor_imbalance``, ``flexible.imbalance_load``"),
    Field("rotor_couple_imbalance_kg_m2", "(4, 2)", "kg m^2",
          "couple imbalance of rotor j, sum m z rho over its heavy spots, the same axes"),
    Field("blade_pitch_offset_rad", "(4, nb)", "rad", "pitch error of blade b of rotor j, added at every station"),
    Field("blade_azimuth", "(nb, 2)", "-",
          "cos and sin of blade b's azimuth 2 pi b / nb from blade a, in the sense of rotation (``blade_azimuths``)"),
    Field("body_inertia", "(3, 3)", "kg m^2", "central body about O_c"),
    Field("arm_length", "(4,)", "m", "arm j's length, root to tip"),
    Field("mast", "", "m", "height of the rotor plane above the arm's axis"),
    Field("body_mass", "", "kg", "central body mass"),
    Field("gravity", "", "m/s^2", "acceleration of gravity (0 switches it off)"),
    Field("fixed_base", "", "-", "1 clamps the central body (test stand), else 0"),
    Field("ground", "GroundTables", "", "the landing gear"),
    Field("aero", "AeroTables", "", "rotor and body aerodynamics"),
    Field("layout", "LayoutData", "", "where each body's coordinates sit (``DofLayout.data``)"),
)
FlexibleTables = table_type("FlexibleTables", FLEXIBLE_FIELDS,
                            "Everything the flexible kernel reads; plain arrays and floats, one tuple for numba.")

LAYOUT_FIELDS = (
    Field("arm_first", "(4,)", "-", "generalised index of arm j's first coordinate"),
    Field("blade_first", "(4, nb)", "-",
          "generalised index of blade (j, b)'s first coordinate (its lag modes); nb blades per rotor"),
    Field("per_rotor", "int", "-", "coordinates per rotor block: its arm's, then each blade's"),
    Field("arm_modes", "int", "-", "arm modes per bending direction"),
    Field("torsion_modes", "int", "-", "arm torsion modes (0 or 1), after the bending ones"),
    Field("lag_modes", "int", "-", "blade lag modes"),
    Field("flap_modes", "int", "-", "blade flap modes"),
)


@dataclass(frozen=True)
class DofLayout:
    """Where each body's modal coordinates sit in the generalised-coordinate vector."""

    arm_modes: int  # per direction (lateral, vertical)
    blade_modes: int  # flap
    blade_lag_modes: int  # lag, at most blade_modes
    torsion_modes: int = 0  # arm torsion (0 or 1), after its bending coordinates
    blades: int = 2  # per rotor

    @property
    def arm_dofs(self) -> int:
        return 2 * self.arm_modes + self.torsion_modes

    @property
    def blade_dofs(self) -> int:
        return self.blade_lag_modes + self.blade_modes

    @property
    def per_rotor(self) -> int:
        return self.arm_dofs + self.blades * self.blade_dofs

    @property
    def flexible_dofs(self) -> int:
        return 4 * self.per_rotor

    @property
    def total(self) -> int:
        return 6 + self.flexible_dofs

    def arm(self, j: int) -> int:
        """Index of arm j's first coordinate (j = 0..3 for rotors 1..4)."""
        return 6 + j * self.per_rotor

    def blade(self, j: int, b: int) -> int:
        return self.arm(j) + self.arm_dofs + b * self.blade_dofs

    def data(self) -> LayoutData:
        """The layout as the kernels read it (``LAYOUT_FIELDS``)."""
        return LayoutData(
            arm_first=np.array([self.arm(j) for j in range(ROTORS)], dtype=np.int64),
            blade_first=np.array([[self.blade(j, b) for b in range(self.blades)] for j in range(ROTORS)],
                                 dtype=np.int64),
            per_rotor=self.per_rotor,
            arm_modes=self.arm_modes,
            torsion_modes=self.torsion_modes,
            lag_modes=self.blade_lag_modes,
            flap_modes=self.blade_modes,
        )


LayoutData = table_type("LayoutData", LAYOUT_FIELDS, "Offsets and sizes of the generalised coordinates.")


def body_directions(kind: str) -> tuple[str, ...]:
    """The directions of a flexible body's coordinates, in their order: ``ARM_DIRECTIONS`` and ``ARM_TORSION``, or
    ``BLADE_DIRECTIONS``."""
    return (*ARM_DIRECTIONS, ARM_TORSION) if kind == "arm" else BLADE_DIRECTIONS


def body_names(layout: DofLayout) -> list[tuple[str, str, int, tuple[int, ...]]]:
    """(name, kind, first index, modes in each of its directions) of every flexible body, in coordinate order; the
    directions are ``body_directions(kind)``."""
    out = []
    for j in range(ROTORS):
        if layout.arm_dofs:
            out.append((f"arm{j + 1}", "arm", layout.arm(j),
                        (layout.arm_modes, layout.arm_modes, layout.torsion_modes)))
        if layout.blade_modes:
            for b, tag in enumerate(BLADE_TAGS[:layout.blades]):
                out.append((f"blade{j + 1}{tag}", "blade", layout.blade(j, b), (layout.blade_lag_modes, layout.blade_modes)))
    return out


@dataclass(frozen=True)
class ArmModes:
    """Component table of one arm (clamped at its root, everything at its tip as tip mass and rotary inertia) and
    its modal matrices."""

    length_m: float
    table: ModalTable | None
    mass: np.ndarray
    stiffness: np.ndarray
    kg1: np.ndarray

    def shapes_at(self, x: np.ndarray, modes: int) -> np.ndarray:
        """The first ``modes`` mode shapes at the stations ``x`` (m from the root), (modes, x.size); none without
        a table."""
        return self.table.shapes.values(x)[:modes] if self.table is not None else np.zeros((0, x.size))


@dataclass(frozen=True)
class Discretisation:
    """Component tables of each arm (``arms``, rotor order: the arms share tube and tip, their lengths may differ)
    and of the blade (identical on every rotor), and their modal matrices."""

    arms: tuple[ArmModes, ...]
    blade_table: ModalTable | None
    blade_mass: np.ndarray
    blade_stiffness: dict[str, np.ndarray]
    blade_kg1: np.ndarray
    arm_tip_mass_kg: float
    arm_tip_inertia_kg_m2: float
    blade_hub_radius_m: float  # the blade root's distance from the rotor axis

    def blade_shapes_at(self, span: np.ndarray, modes: int) -> np.ndarray:
        """The blade's first ``modes`` mode shapes at the stations ``span`` (m from its root), (modes, span.size);
        none without a table (as ``ArmModes.shapes_at``)."""
        return (self.blade_table.shapes.values(span)[:modes] if self.blade_table is not None
                else np.zeros((0, span.size)))


def rotor_polar_inertia(vehicle: Vehicle) -> float:
    """Polar moment of inertia of one spinning rotor (hub + its undeformed blades) about its axis."""
    b, r = vehicle.blade, vehicle.rotor
    blade_polar = r.blades * b.mass_per_length_kg_m * ((b.hub_radius_m + b.length_m) ** 3 - b.hub_radius_m**3) / 3.0
    return r.hub_mass_kg * r.hub_radius_of_gyration_m**2 + blade_polar


def arm_modes(vehicle: Vehicle, length_m: float) -> ArmModes:
    """Mode shapes and modal matrices of an arm of this vehicle's tube and tip, ``length_m`` long."""
    arm = vehicle.arm
    empty = np.zeros((0, 0))
    if not arm.modes:
        return ArmModes(length_m, None, empty, empty, empty)
    tip_mass = vehicle.mass_at_arm_tip_kg
    tip_inertia = vehicle.inertia_at_arm_tip_kg_m2
    rho_a = arm.mass_per_length_kg_m
    shapes = mode_shapes(
        length_m,
        arm.modes,
        mass_ratio=tip_mass / (rho_a * length_m),
        inertia_ratio=tip_inertia / (rho_a * length_m**3),
    )
    table = modal_table(shapes, vehicle.numerics.quadrature_points)
    return ArmModes(length_m, table, modal_mass(table, rho_a, tip_mass, tip_inertia),
                    modal_stiffness(table, arm.bending_stiffness_nm2),
                    geometric_stiffness_per_rate2(table, rho_a, arm.root_radius_m, tip_mass))


def discretise(vehicle: Vehicle) -> Discretisation:
    """Mode shapes and modal matrices of the arms and of the blade of this vehicle (arms of equal length share
    theirs)."""
    blade = vehicle.blade
    n_points = vehicle.numerics.quadrature_points
    tip_mass = vehicle.mass_at_arm_tip_kg
    tip_inertia = vehicle.inertia_at_arm_tip_kg_m2
    empty = np.zeros((0, 0))
    blade_table = None
    by_length = {length: arm_modes(vehicle, length) for length in dict.fromkeys(vehicle.arm_lengths_m)}
    blade_k: dict[str, np.ndarray] = {"lag": empty, "flap": empty}
    blade_mass = blade_kg1 = empty
    if blade.modes:
        shapes = mode_shapes(blade.length_m, blade.modes)
        blade_table = modal_table(shapes, n_points)
        blade_mass = modal_mass(blade_table, blade.mass_per_length_kg_m)
        blade_k = {
            "lag": modal_stiffness(blade_table, blade.lag_stiffness_nm2),
            "flap": modal_stiffness(blade_table, blade.flap_stiffness_nm2),
        }
        blade_kg1 = geometric_stiffness_per_rate2(blade_table, blade.mass_per_length_kg_m, blade.hub_radius_m)
    return Discretisation(
        arms=tuple(by_length[length] for length in vehicle.arm_lengths_m),
        blade_table=blade_table,
        blade_mass=blade_mass,
        blade_stiffness=blade_k,
        blade_kg1=blade_kg1,
        arm_tip_mass_kg=tip_mass,
        arm_tip_inertia_kg_m2=tip_inertia,
        blade_hub_radius_m=blade.hub_radius_m,
    )


def _modal_damping(mass: np.ndarray, stiffness: np.ndarray, ratios: tuple[float, ...]) -> np.ndarray:
    """Damping C = M Phi diag(2 zeta_n w_n) Phi^T M from the modes (w_n, Phi, mass-normalised) of ``stiffness`` and
    ``mass`` (classical modal damping): mode n of that pair decays with the ratio zeta_n."""
    if mass.size == 0:
        return mass.copy()
    from scipy.linalg import eigh

    w2, vecs = eigh(stiffness, mass)
    zeta = np.asarray(ratios)
    return mass @ vecs @ np.diag(2.0 * zeta * np.sqrt(np.maximum(w2, 0.0))) @ vecs.T @ mass


def _symmetric(a: np.ndarray) -> np.ndarray:
    """A matrix that is symmetric in exact arithmetic, made exactly symmetric (so is the mass matrix built from it)."""
    return np.ascontiguousarray(0.5 * (a + a.T), dtype=float)


def _stator_cloud(mass: float, inertia: float) -> tuple[np.ndarray, np.ndarray]:
    """Six equal masses at +-a on the three axes: total ``mass``, rotary inertia 2/3 m a^2 = ``inertia``."""
    if mass <= 0.0:
        return np.zeros((1, 3)), np.zeros(1)
    a = math.sqrt(1.5 * inertia / mass) if inertia > 0.0 else 0.0
    offsets = np.array([[a, 0, 0], [-a, 0, 0], [0, a, 0], [0, -a, 0], [0, 0, a], [0, 0, -a]], dtype=float)
    return offsets, np.full(6, mass / 6.0)


def _sums(masses: np.ndarray, x: np.ndarray) -> np.ndarray:
    """[sum m, sum m x, sum m x^2] of a beam's quadrature points (``flexible._beam_add``)."""
    return np.array([masses.sum(), masses @ x, masses @ x**2], dtype=float)


def cloud_moments(offsets: np.ndarray, masses: np.ndarray) -> np.ndarray:
    """Moments of a rigid point cloud: [M, c (3), H (6: xx yy zz xy xz yz)] with M = sum m, c = sum m x / M its
    centroid and H = sum m (x - c)(x - c)^T its second moment about the centroid (c = 0 and H = 0 if M = 0)."""
    total = float(np.sum(masses))
    c = (masses @ offsets) / total if total > 0.0 else np.zeros(3)
    d = offsets - c
    h = (d * masses[:, None]).T @ d
    return np.array([total, *c, h[0, 0], h[1, 1], h[2, 2], h[0, 1], h[0, 2], h[1, 2]], dtype=float)


def rotor_imbalance(vehicle: Vehicle) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per rotor (rotor order) its static imbalance (4, 2) kg m and couple imbalance (4, 2) kg m^2 as vectors in its
    plane's axes turning with blade a, and its blades' pitch errors (4, nb) rad (``rotor.balance``).

    A heavy spot at angle phi from blade a in the sense of rotation lies at s_j phi about the rotor axis (s_j the
    spin sign: the rotor frame's azimuth is s_j times the angle turned): U (cos s_j phi, sin s_j phi)."""
    balance = vehicle.rotor.balance
    spin = [p.spin_sign for p in sorted(vehicle.rotors, key=lambda r: r.number)]

    def in_plane(magnitudes, phases_deg) -> np.ndarray:
        angle = np.radians(np.asarray(phases_deg, dtype=float)) * np.asarray(spin)
        return np.asarray(magnitudes, dtype=float)[:, None] * np.column_stack([np.cos(angle), np.sin(angle)])

    return (in_plane(vehicle.rotor_static_imbalance_kg_m, balance.static_phase_deg),
            in_plane(balance.couple_kg_m2, balance.couple_phase_deg),
            np.array(balance.blade_pitch_offset_rad, dtype=float))


def build_tables(vehicle: Vehicle, fixed_base: bool = False) -> tuple[FlexibleTables, DofLayout, Discretisation]:
    """Tables of the flexible model.  ``fixed_base`` clamps the central body (a test stand, for validation)."""
    disc = discretise(vehicle)
    arm, blade, rotor = vehicle.arm, vehicle.blade, vehicle.rotor
    layout = DofLayout(arm.modes, blade.modes, blade.lag_modes, arm.torsion_modes, rotor.blades)
    order = sorted(vehicle.rotors, key=lambda r: r.number)
    frames = np.zeros((4, 3, 3))
    roots = np.zeros((4, 3))
    for j, placement in enumerate(order):
        a = math.radians(placement.arm_azimuth_deg)
        ex = np.array([math.cos(a), math.sin(a), 0.0])
        ez = np.array([0.0, 0.0, 1.0])
        frames[j] = np.column_stack([ex, np.cross(ez, ex), ez])
        roots[j] = arm.root_radius_m * ex
    spin = np.array([p.spin_sign for p in order])

    def table_arrays(table: ModalTable | None, rho_a: float, offset: float, length: float):
        if table is None:  # no retained modes: quadrature of the undeformed beam only
            x, w = np.polynomial.legendre.leggauss(vehicle.numerics.quadrature_points)
            x = 0.5 * length * (x + 1.0)
            w = 0.5 * length * w
            return x + offset, rho_a * w, np.zeros((0, x.size)), np.zeros(0), np.zeros(0)
        return table.x + offset, rho_a * table.weights, table.phi, table.phi_tip, table.dphi_tip

    arm_x, arm_m, arm_phi, arm_phi_tip, arm_dphi_tip = (
        np.ascontiguousarray(np.stack(column), dtype=float)
        for column in zip(*(table_arrays(a.table, arm.mass_per_length_kg_m, 0.0, a.length_m) for a in disc.arms)))
    blade_r, blade_m, blade_phi, _, _ = table_arrays(
        disc.blade_table, blade.mass_per_length_kg_m, blade.hub_radius_m, blade.length_m
    )

    stator_offset, stator_m = _stator_cloud(arm.tip_mass_kg, arm.tip_rotary_inertia_kg_m2)
    ring = rotor.hub_radius_of_gyration_m
    angles = 2.0 * math.pi * np.arange(HUB_RING_POINTS) / HUB_RING_POINTS
    hub_offset = np.column_stack([ring * np.cos(angles), ring * np.sin(angles), np.zeros(HUB_RING_POINTS)])
    hub_m = np.full(HUB_RING_POINTS, rotor.hub_mass_kg / HUB_RING_POINTS)

    nam, nbm = arm.modes, blade.modes
    arm_c = np.zeros((4, 2, nam, nam))
    if nam:
        for j, a in enumerate(disc.arms):
            arm_c[j] = _modal_damping(a.mass, a.stiffness, arm.damping_ratio)
    blade_k, blade_c = blade_stiffness_damping(vehicle, disc)
    torsion_k, torsion_c = torsion_tables(vehicle)

    gear = vehicle.landing_gear
    static_imbalance, couple_imbalance, pitch_offset = rotor_imbalance(vehicle)
    tables = FlexibleTables(
        arm_frame=frames,
        arm_root=roots,
        spin_sign=spin,
        arm_x=arm_x,
        arm_m=arm_m,
        arm_phi=arm_phi,
        arm_phi_tip=arm_phi_tip,
        arm_dphi_tip=arm_dphi_tip,
        arm_k=np.ascontiguousarray(np.stack([a.stiffness if nam else np.zeros((0, 0)) for a in disc.arms])),
        arm_kg=np.ascontiguousarray(np.stack([a.kg1 if nam else np.zeros((0, 0)) for a in disc.arms])),
        arm_c=arm_c,
        arm_torsion_k=torsion_k,
        arm_torsion_c=torsion_c,
        arm_mphi=np.stack([phi @ m for phi, m in zip(arm_phi, arm_m)]),
        arm_mphiphi=np.stack([_symmetric((phi * m) @ phi.T) for phi, m in zip(arm_phi, arm_m)]),
        arm_mxphi=np.stack([phi @ (m * x) for phi, m, x in zip(arm_phi, arm_m, arm_x)]),
        arm_sums=np.stack([_sums(m, x) for m, x in zip(arm_m, arm_x)]),
        stator_offset=stator_offset,
        stator_m=stator_m,
        hub_offset=hub_offset,
        hub_m=hub_m,
        stator_moments=cloud_moments(stator_offset, stator_m),
        hub_moments=cloud_moments(hub_offset, hub_m),
        blade_r=np.ascontiguousarray(blade_r),
        blade_m=np.ascontiguousarray(blade_m),
        blade_phi=np.ascontiguousarray(blade_phi, dtype=float),
        blade_k=blade_k,
        blade_kg=np.ascontiguousarray(disc.blade_kg1 if nbm else np.zeros((0, 0))),
        blade_c=blade_c,
        blade_mphi=np.ascontiguousarray(blade_phi @ blade_m, dtype=float),
        blade_mphiphi=_symmetric((blade_phi * blade_m) @ blade_phi.T),
        blade_mxphi=np.ascontiguousarray(blade_phi @ (blade_m * blade_r), dtype=float),
        blade_sums=_sums(blade_m, blade_r),
        rotor_static_imbalance_kg_m=static_imbalance,
        rotor_couple_imbalance_kg_m2=couple_imbalance,
        blade_pitch_offset_rad=pitch_offset,
        blade_azimuth=blade_azimuths(rotor.blades),
        body_inertia=np.diag(vehicle.central_body_inertia_kg_m2),
        arm_length=np.array(vehicle.arm_lengths_m, dtype=float),
        mast=rotor.mast_height_m,
        body_mass=vehicle.central_body_mass_kg,
        gravity=GRAVITY_M_S2,
        fixed_base=1.0 if fixed_base else 0.0,
        ground=GroundTables(
            feet=np.array(gear.feet_m, dtype=float),
            airframe=np.array(vehicle.contact_points_m, dtype=float).reshape(-1, 3),
            stiffness=gear.stiffness_n_m,
            damping=gear.damping_n_s_m,
            friction=gear.friction_coefficient,
            friction_speed=gear.friction_speed_m_s,
        ),
        aero=aero_tables(vehicle, blade_r, blade_m / blade.mass_per_length_kg_m),
        layout=layout.data(),
    )
    return tables, layout, disc


def blade_azimuths(blades: int) -> np.ndarray:
    """(cos, sin) of each blade's azimuth 2 pi b / blades from blade a, (blades, 2); the multiples of pi / 2 exact
    (blade b of a two-blade rotor is blade a's axes with x and y flipped)."""
    angle = 2.0 * math.pi * np.arange(blades) / blades
    table = np.column_stack([np.cos(angle), np.sin(angle)])
    return np.where(np.abs(table) < 1e-15, 0.0, table)


def blade_stiffness_damping(vehicle: Vehicle, disc: Discretisation) -> tuple[np.ndarray, np.ndarray]:
    """The blade's modal stiffness and damping [lag, flap], each (2, nbm, nbm) (lag: its leading ``lag_modes`` block
    of the same shapes).

    The file's damping ratios hold where the blade works: at the rotor's hover speed W_h, for the modes of
    (K + W_h^2 K_g1, M) in flap and (K + W_h^2 (K_g1 - M), M) in lag (``beam.component_frequencies``), whose
    frequencies centrifugal stiffening raises 4x above the blade's at rest.  C is constant, so at another rotor
    speed a mode's ratio is about zeta w_h / w (lower when the blade is stiffer)."""
    blade, nbm = vehicle.blade, vehicle.blade.modes
    k = np.zeros((2, nbm, nbm))
    c = np.zeros((2, nbm, nbm))
    if not nbm:
        return k, c
    hover2 = vehicle.rotor.hover_speed_rad_s**2
    for d, name in enumerate(BLADE_DIRECTIONS):
        k[d] = disc.blade_stiffness[name]
        n = blade.lag_modes if name == "lag" else nbm
        mass = disc.blade_mass[:n, :n]
        at_hover = k[d, :n, :n] + hover2 * (disc.blade_kg1[:n, :n] - (mass if name == "lag" else 0.0))
        c[d, :n, :n] = _modal_damping(mass, at_hover, blade.damping_ratio[:n])
    return k, c


def torsion_tables(vehicle: Vehicle) -> tuple[np.ndarray, np.ndarray]:
    """Stiffness GJ / L (N m/rad) and damping (N m s/rad) of each arm's torsion coordinate q_t (rotor order), the
    twist of the tip section about the arm axis, with theta_x(x) = (x / L) q_t along the tube (zeros with
    ``torsion_modes`` = 0).

    The strain energy 1/2 GJ int theta_x'^2 dx gives k_t = GJ / L.  The inertia is that of everything the tip
    carries, which the kinematics turns with R_x(q_t) (``flexible._arm_tip``): about the arm axis I_t =
    ``Vehicle.inertia_at_arm_tip_kg_m2`` (the stator, the spinning parts' mean transverse inertia, their mass at the
    mast height; a two-blade rotor's varies at 2/rev about this mean).  The tube's own polar inertia rho J L / 3 is left out as
    Euler-Bernoulli bending leaves out the sections' rotary inertia (3.3e-7 kg m^2 against I_t = 7.5e-5 on xsf.toml:
    0.2 % on the frequency).  So the mode is that of a light shaft with a tip inertia, w_t = sqrt(GJ / (L I_t)) (the
    limit rho J L / I_t -> 0 of beta L tan(beta L) = rho J L / I_t), and c_t = 2 zeta_t w_t I_t damps it with the
    file's ratio."""
    arm = vehicle.arm
    lengths = np.array(vehicle.arm_lengths_m, dtype=float)
    if not arm.torsion_modes:
        return np.zeros(lengths.size), np.zeros(lengths.size)
    k_t = arm.torsion_stiffness_nm2 / lengths
    inertia = vehicle.inertia_at_arm_tip_kg_m2
    return k_t, 2.0 * arm.torsion_damping_ratio * np.sqrt(k_t * inertia)


def aero_tables(vehicle: Vehicle, station_r: np.ndarray, station_dr: np.ndarray) -> AeroTables:
    """The aerodynamic tables of ``vehicle`` at the blade-element stations (r, dr), collective pitch and profile drag
    calibrated to its k_L and k_D at hover (``aero.calibrate``)."""
    from .aero import calibrate

    air, blade, rotor = vehicle.aerodynamics, vehicle.blade, vehicle.rotor
    radius = blade.hub_radius_m + blade.length_m
    tables = AeroTables(
        density=air.air_density_kg_m3,
        lift_slope=air.lift_slope_per_rad,
        zero_lift_angle=air.zero_lift_angle_rad,
        stall_angle=air.stall_angle_rad,
        stall_blend=air.stall_blend_rad,
        profile_drag=0.0,
        chord=blade.chord_m,
        radius=radius,
        disc_area=math.pi * radius**2,
        blades=float(rotor.blades),
        ground_min_height=air.ground_effect_min_height_ratio * radius,
        station_r=np.ascontiguousarray(station_r, dtype=float),
        station_dr=np.ascontiguousarray(station_dr, dtype=float),
        station_pitch=np.zeros(station_r.size),
        body_drag_area=np.array(air.body_drag_area_m2, dtype=float),
    )
    if air.air_density_kg_m3 <= 0.0:
        return tables
    twist = air.twist_rad * (station_r - blade.hub_radius_m) / blade.length_m
    hover = rotor.hover_speed_rad_s
    pitch, cd0 = calibrate(tables, twist, hover, rotor.lift_coefficient_n_s2 * hover**2,
                           rotor.drag_coefficient_nm_s2 * hover**2)
    return tables._replace(station_pitch=np.ascontiguousarray(pitch), profile_drag=cd0)


def retained_frequencies_hz(
    vehicle: Vehicle, rotor_speed_rad_s: float, disc: Discretisation | None = None, arm: int = 0
) -> dict[str, list[float]]:
    """Component-mode frequencies of the model as simulated, by body kind and direction, at a rotor speed: the
    arm's of rotor ``arm`` + 1 (rotor order; the arms differ only where their lengths do) and the blade's.

    Blades carry the centrifugal stiffening of ``rotor_speed_rad_s`` (and the in-plane softening for lag); arms are
    not spinning (their stiffening comes from the body's rate, zero here); the torsion mode is the tip's mean inertia
    on the tube (``torsion_tables``).  ``disc``: this vehicle's
    discretisation, if the caller already has it.
    """
    disc = disc or discretise(vehicle)
    out: dict[str, list[float]] = {}
    if vehicle.arm.modes:
        f = component_frequencies(disc.arms[arm].mass, disc.arms[arm].stiffness)
        for d in ARM_DIRECTIONS:
            out[f"arm/{d}"] = [float(v) for v in f]
    if vehicle.arm.torsion_modes:
        k_t, _ = torsion_tables(vehicle)
        out[f"arm/{ARM_TORSION}"] = [math.sqrt(k_t[arm] / disc.arm_tip_inertia_kg_m2) / (2.0 * math.pi)]
    for d in BLADE_DIRECTIONS:
        n = blade_direction_modes(vehicle)[d]
        if n:
            f = component_frequencies(
                disc.blade_mass[:n, :n],
                disc.blade_stiffness[d][:n, :n],
                disc.blade_kg1[:n, :n],
                rotor_speed=rotor_speed_rad_s,
                in_plane=(d == "lag"),
            )
            out[f"blade/{d}"] = [float(v) for v in f]
    return out


def blade_direction_modes(vehicle: Vehicle) -> dict[str, int]:
    """Retained blade modes by direction (``BLADE_DIRECTIONS``)."""
    return {"lag": vehicle.blade.lag_modes, "flap": vehicle.blade.modes}


def structural_stiffness(tables: FlexibleTables, layout: DofLayout) -> np.ndarray:
    """Block-diagonal modal stiffness K of all flexible coordinates (paper eq. 27-29), without stiffening."""
    k = np.zeros((layout.flexible_dofs, layout.flexible_dofs))
    nam, nbl, nbf = layout.arm_modes, layout.blade_lag_modes, layout.blade_modes
    for j in range(ROTORS):
        for d in range(2):
            o = layout.arm(j) - 6 + d * nam
            k[o : o + nam, o : o + nam] = tables.arm_k[j]
        if layout.torsion_modes:
            o = layout.arm(j) - 6 + 2 * nam
            k[o, o] = tables.arm_torsion_k[j]
        for b in range(layout.blades):
            for d, (first, n) in enumerate(((0, nbl), (nbl, nbf))):
                o = layout.blade(j, b) - 6 + first
                k[o : o + n, o : o + n] = tables.blade_k[d, :n, :n]
    return k


FLAP_FIELDS = (
    Field("station_phi", "(Nb,)", "-", "the equivalent flap shape at the blade-element stations (1 at the tip)"),
    Field("mass", "", "kg", "its generalised mass sum_i m_i phi_i^2"),
    Field("stiffness", "", "N/m", "its elastic stiffness"),
    Field("kg1", "", "kg", "its centrifugal stiffening per (rad/s)^2"),
    Field("damping", "", "N s/m", "its material damping"),
    Field("mxphi", "", "kg m", "sum_i m_i r_i phi_i (r from the rotor axis): its gyroscopic coupling"),
)
FlapTables = table_type("FlapTables", FLAP_FIELDS, "The rigid model's equivalent flapping blade "
                        "(``aero.disc_loads``): one flap shape of the flexible model's blade.")


def flap_tables(flex: FlexibleTables, speed: float) -> FlapTables:
    """The flexible blade's first rotating flap mode at the rotor speed ``speed`` (rad/s) as one Ritz shape.

    With the blade's flap matrices M, K, K_g1 and C (``flex.blade_*``, the clamped-free shapes phi_k), v is the
    lowest eigenvector of (K + speed^2 K_g1) v = w^2 M v scaled to a unit tip deflection (every phi_k(tip) = 1:
    sum v_k = 1), and the shape is phi = sum v_k phi_k, with mass v^T M v, stiffness v^T K v, stiffening v^T K_g1 v,
    damping v^T C v and gyroscopic coupling v^T (sum m r phi_k).  Its rotating frequency is the flexible blade's
    first flap frequency exactly at ``speed`` and within the Ritz error of one shape at other speeds; with one flap
    mode retained it is that mode.  Blades without flap modes do not flap: a zero shape (unit stiffness, no mass,
    so the flap solution is identically zero)."""
    n = flex.blade_phi.shape[0]
    if n == 0:
        return FlapTables(station_phi=np.zeros(flex.blade_r.size), mass=0.0, stiffness=1.0, kg1=0.0, damping=0.0,
                          mxphi=0.0)
    from scipy.linalg import eigh

    mass = flex.blade_mphiphi
    _, vecs = eigh(flex.blade_k[1] + speed**2 * flex.blade_kg, mass)
    v = vecs[:, 0] / vecs[:, 0].sum()
    return FlapTables(
        station_phi=np.ascontiguousarray(v @ flex.blade_phi),
        mass=float(v @ mass @ v),
        stiffness=float(v @ flex.blade_k[1] @ v),
        kg1=float(v @ flex.blade_kg @ v),
        damping=float(v @ flex.blade_c[1] @ v),
        mxphi=float(v @ flex.blade_mxphi),
    )
