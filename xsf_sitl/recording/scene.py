"""The 3D scene of a recording: the deflected arms and blades of the XSF in body axes, drawn with their deflections
exaggerated so that millimetres show.

The scene is the dynamics' own kinematic chain (``flexible.deformed_points``, the functions the assembly uses:
linear beams, exact tip-section rotation, swivel, azimuth, mast) evaluated with every modal coordinate multiplied
by the exaggeration factor k, so every deflection and tip slope is k times its value:

    arm j, body axes:   root_j + C_j (x, k v(x), k w(x)),   v, w = sum_n phi_n(x) q_n (lateral, vertical)
    tip section:        t = (L, k v(L), k w(L)),   R_u from the tip slopes k v'(L), k w'(L)
    rotor point:        t + R_u R_x(beta_j) (m0 + R_z(psi_j + 2 pi b / nb) (r, k lag(r), k flap(r))),  m0 = (0, 0, -mast)

:func:`scene_strips` is the one place the recorder takes this geometry from (``tests/reference/scene_geometry.py``
rebuilds it independently in numpy to check it).
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from ..dynamics.flexible import deformed_points
from ..dynamics.simulation import Simulation
from ..dynamics.structure import ROTORS
from ..vehicle import GRAVITY_M_S2, Vehicle

DISPLAY_FRACTION = 0.25  # default exaggeration: the hover arm-tip deflection is drawn at ~1/4 of the arm length

# (modal_coords (F, n_flexible), azimuth_rad (F, 4), swivel_rad (F, 4)) -> (arms (F, 4, Na, 3), blades (F, 4 nb, Nb, 3))
Strips = Callable[[np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def scene_strips(sim: Simulation, exaggeration: float) -> Strips:
    """The polylines of the arms and blades of ``sim``'s vehicle for F frames, body axes (m), deflections times
    ``exaggeration``, from the dynamics' kinematic chain (module docstring).

    The arms are sampled at the root, the quadrature points and the tip, the blades at the blade root, the
    quadrature points and the tip.  The returned function takes ``modal_coords`` (F, n_flexible; n_flexible 0 for
    the rigid model), ``azimuth_rad`` and ``swivel_rad`` (F, 4) and gives the arms (F, 4, Na + 1, 3), root to tip
    then the rotor centre (up the mast), and the blades (F, 4 nb, Nb + 1, 3) of nb per rotor in the order 1a, 1b
    (, 1c), 2a, ... (``blueprint.blade_names``), from the rotor centre through the blade root to the tip.
    """
    model, vehicle = sim.system, sim.vehicle
    tables, layout, disc = model.flexible_tables, model.flexible_layout, model.discretisation
    blade = vehicle.blade
    span = np.concatenate([[0.0], disc.blade_table.x, [blade.length_m]]) if disc.blade_table is not None \
        else np.array([0.0, blade.length_m])
    arm_x = np.stack([np.concatenate([[0.0], a.table.x, [a.length_m]]) if a.table is not None
                      else np.array([0.0, a.length_m]) for a in disc.arms])  # each arm's stations
    blade_r = blade.hub_radius_m + span
    arm_phi = np.stack([a.shapes_at(x, layout.arm_modes) for a, x in zip(disc.arms, arm_x)])
    blade_phi = disc.blade_shapes_at(span, layout.blade_modes)
    arm_phi, blade_phi = np.ascontiguousarray(arm_phi), np.ascontiguousarray(blade_phi)
    k = float(exaggeration)
    arms = np.empty((ROTORS, arm_x.shape[1], 3))
    nb = layout.blades
    blades = np.empty((ROTORS, nb, blade_r.size, 3))
    centres, axes = np.empty((ROTORS, 3)), np.empty((ROTORS, 3))

    def strips(modal_coords: np.ndarray, azimuth_rad: np.ndarray, swivel_rad: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
        frames = modal_coords.shape[0]
        arms_out = np.empty((frames, ROTORS, arm_x.shape[1] + 1, 3))
        blades_out = np.empty((frames, ROTORS * nb, blade_r.size + 1, 3))
        q = np.zeros(layout.flexible_dofs)
        for f in range(frames):
            if modal_coords.shape[1]:
                q = k * np.ascontiguousarray(modal_coords[f], dtype=float)
            deformed_points(tables, q, np.ascontiguousarray(azimuth_rad[f], dtype=float),
                            np.ascontiguousarray(swivel_rad[f], dtype=float), arm_x, arm_phi, blade_r, blade_phi,
                            arms, blades, centres, axes)
            arms_out[f, :, :-1], arms_out[f, :, -1] = arms, centres
            blades_out[f, :, 0] = centres.repeat(nb, axis=0)
            blades_out[f, :, 1:] = blades.reshape(ROTORS * nb, -1, 3)
        return arms_out, blades_out

    return strips


def default_exaggeration(vehicle: Vehicle) -> float:
    """Deflection scale factor that draws the hover arm-tip deflection at about a quarter of the arm length.

    The hover deflection is that of a cantilever (EI, length L, weight rho A g per length) under the net tip load
    M g / 4 - m_tip g: d = F L^3 / (3 EI) - rho A g L^4 / (8 EI) (11.5 mm for the paper's XSF).  The factor
    DISPLAY_FRACTION L / |d| is rounded to 1, 2 or 5 times a power of ten, and is at least 1: 5 for the paper's
    vehicle (58 mm drawn for 11.5 mm), 500 for the carbon-fibre one.
    """
    arm = vehicle.arm
    ei, length = arm.bending_stiffness_nm2, max(vehicle.arm_lengths_m)
    tip_load = GRAVITY_M_S2 * (vehicle.total_mass_kg / 4.0 - vehicle.mass_at_arm_tip_kg)
    deflection = abs(
        tip_load * length**3 / (3.0 * ei) - arm.mass_per_length_kg_m * GRAVITY_M_S2 * length**4 / (8.0 * ei)
    )
    if deflection == 0.0:
        return 1.0
    raw = DISPLAY_FRACTION * length / deflection
    if raw <= 1.0:
        return 1.0
    decade = 10.0 ** math.floor(math.log10(raw))
    return min((c * decade for c in (1.0, 2.0, 5.0, 10.0)), key=lambda c: abs(math.log(raw / c)))
