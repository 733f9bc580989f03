"""The deformed shapes of the vehicle at a state, from the dynamics' own kinematic chain (for the recorder).

``deformed_shapes`` evaluates the chain of ``flexible.py`` (its module docstring: linear beams, exact tip-section
rotation R_u, swivel R_x(beta), azimuth R_z(psi), mast m0) at stations along every arm and blade, with the same
compiled functions the assembly uses (``flexible.deformed_points``).  Everything is in body FRD axes, relative
to O_c, in metres; no exaggeration (a viewer scales the deflections itself).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .flexible import deformed_points
from .structure import ROTORS, Discretisation, DofLayout, FlexibleTables


@dataclass(frozen=True)
class DeformedShapes:
    """Centre lines and rotor frames of the deformed vehicle, body FRD axes relative to O_c (m).

    ``arm_stations_m`` (4, Sa): distance of each arm station from its arm's root along the undeformed arm;
    ``blade_stations_m`` (Sb,): distance of each blade station from the rotor axis (the first is the blade root);
    ``arms`` (4, Sa, 3): arm centre-line points of rotors 1..4; ``blades`` (4, nb, Sb, 3): blade a (azimuth psi),
    blade b (psi + 2 pi / nb), ... of each rotor; ``rotor_centres`` (4, 3): the hub centres H; ``rotor_axes`` (4, 3): the unit
    rotor axes (the flap direction, along the body's z (down) when neither the arm bends nor the rotor swivels).
    """

    arm_stations_m: np.ndarray
    blade_stations_m: np.ndarray
    arms: np.ndarray
    blades: np.ndarray
    rotor_centres: np.ndarray
    rotor_axes: np.ndarray


def deformed_shapes(
    tables: FlexibleTables,
    layout: DofLayout,
    disc: Discretisation,
    modal_coords: np.ndarray,
    azimuth_rad: np.ndarray,
    swivel_rad: np.ndarray,
    arm_stations_m: np.ndarray,
    blade_stations_m: np.ndarray,
) -> DeformedShapes:
    """The shapes at modal coordinates (``layout``'s order), azimuths and swivels (4 each), at the given stations:
    arm stations from the root (0 .. arm length; (4, Sa), one row per arm, or (Sa,) for every arm), blade stations
    from the rotor axis (hub radius .. hub radius + blade length)."""
    arm_x = np.ascontiguousarray(np.broadcast_to(arm_stations_m, (ROTORS, np.shape(arm_stations_m)[-1])), dtype=float)
    blade_r = np.ascontiguousarray(blade_stations_m, dtype=float)
    hub = disc.blade_hub_radius_m
    arm_phi = np.stack([a.shapes_at(x, layout.arm_modes) for a, x in zip(disc.arms, arm_x)])
    blade_phi = disc.blade_shapes_at(blade_r - hub, layout.blade_modes)
    arms = np.zeros((ROTORS, arm_x.shape[1], 3))
    blades = np.zeros((ROTORS, layout.blades, blade_r.size, 3))
    centres, axes = np.zeros((ROTORS, 3)), np.zeros((ROTORS, 3))
    deformed_points(tables, np.ascontiguousarray(modal_coords, dtype=float),
                    np.ascontiguousarray(azimuth_rad, dtype=float), np.ascontiguousarray(swivel_rad, dtype=float),
                    arm_x, np.ascontiguousarray(arm_phi), blade_r,
                    np.ascontiguousarray(blade_phi[: layout.blade_modes]), arms, blades, centres, axes)
    return DeformedShapes(arm_x, blade_r, arms, blades, centres, axes)
