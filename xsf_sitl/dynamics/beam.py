r"""Euler-Bernoulli beam component modes used as Rayleigh-Ritz shape functions.

A uniform beam of length L, bending stiffness EI and mass per length rho A is clamped at x = 0 and carries at
x = L a point mass M with rotary inertia J.  Its transverse deflection obeys

    EI w'''' + rho A w_tt = 0,      w(0) = w'(0) = 0,
    EI w''(L)  = -J w_tt'(L)        (moment balance of the tip rotary inertia),
    EI w'''(L) =  M w_tt(L)         (shear-force balance of the tip mass),

which follow from the boundary terms of the virtual work
int (rho A w_tt dw + EI w'' dw'') dx + M w_tt(L) dw(L) + J w_tt'(L) dw'(L) = 0.  For free vibration
w = phi(x) sin(omega t) they read EI phi''(L) = J omega^2 phi'(L) and EI phi'''(L) = -M omega^2 phi(L); with
omega^2 = (b/L)^4 EI / (rho A), mu = M / (rho A L) and j = J / (rho A L^3) they become

    L phi''(L) = j b^4 phi'(L),      L^3 phi'''(L) = -mu b^4 phi(L),

the modes are

    phi_n(x) = c_n [cosh(b_n x/L) - cos(b_n x/L) - sigma_n (sinh(b_n x/L) - sin(b_n x/L))],

and a nontrivial sigma_n exists only where b = b_n L is a root of the frequency equation

    1 + cos b cosh b + mu b (cos b sinh b - sin b cosh b) - j b^3 (sin b cosh b + cos b sinh b)
      + mu j b^4 (1 - cos b cosh b) = 0,

which is 1 + cos b cosh b = 0 for the clamped-free beam (mu = j = 0).  sigma_n is taken from the shear
condition, sigma = [sinh b - sin b + mu b (cosh b - cos b)] / [cosh b + cos b + mu b (sinh b - sin b)], whose
denominator is positive for all b > 0 and mu >= 0; at a root it equals the moment-condition value
[cosh b + cos b - j b^3 (sinh b + sin b)] / [sinh b + sin b - j b^3 (cosh b - cos b)], and for mu = j = 0 it is
(cosh b + cos b) / (sinh b + sin b).  Every mode is scaled to phi_n(L) = +1, so the first modal coordinate is the
tip deflection in metres.

The modes are tabulated at Gauss-Legendre points of [0, L] (ModalTable) and reduced to the modal invariants of a
Rayleigh-Ritz model q(t): the mass M_ij, the elastic stiffness K_ij and the centrifugal (Southwell) stiffness per
squared rotation rate K_g1,ij, from which component_frequencies gives the natural frequencies.  The hyperbolic terms
cancel for large b x / L; plain evaluation is accurate for the few modes (up to about 4) a simulator retains.
"""

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.linalg import eigh
from scipy.optimize import brentq

# brentq stopping tolerances on b: far below the 1e-10 accuracy promised for the roots.
_XTOL = 1e-14
_RTOL = 4.0 * np.finfo(float).eps
# Root scan of the tip-mass frequency equation: start just above b = 0 (where the scaled equation equals 2) and
# step finely enough that no two roots (spaced roughly pi apart) fall between neighbouring grid points.
_SCAN_START = 1e-3
_SCAN_STEP = 1e-3


def _check_n_modes(n_modes: int) -> None:
    if n_modes < 1:
        raise ValueError(f"n_modes must be at least 1, got {n_modes}")


def clamped_free_roots(n_modes: int) -> np.ndarray:
    """Roots b_n = beta_n L of the clamped-free frequency equation 1 + cos b cosh b = 0, ascending.

    The n-th root is the only zero of the scaled equation 1/cosh b + cos b on [(n-1) pi, n pi], the interval
    centred on (2n-1) pi / 2; brentq resolves it to about 1e-14.
    """
    _check_n_modes(n_modes)

    def scaled(b: float) -> float:
        return 1.0 / np.cosh(b) + np.cos(b)

    return np.array(
        [brentq(scaled, (n - 1) * np.pi, n * np.pi, xtol=_XTOL, rtol=_RTOL) for n in range(1, n_modes + 1)]
    )


def _tip_mass_equation_scaled(b: npt.ArrayLike, mu: float, j: float) -> np.ndarray:
    """Left-hand side of the tip-mass frequency equation divided by cosh b (no overflow, same sign)."""
    b = np.asarray(b, dtype=float)
    sech = 1.0 / np.cosh(b)
    tanh = np.tanh(b)
    cos = np.cos(b)
    sin = np.sin(b)
    return (
        sech
        + cos
        + mu * b * (cos * tanh - sin)
        - j * b**3 * (sin + cos * tanh)
        + mu * j * b**4 * (sech - cos)
    )


def tip_mass_roots(n_modes: int, mass_ratio: float, inertia_ratio: float) -> np.ndarray:
    """Roots b_n = beta_n L of a clamped beam with tip mass and tip rotary inertia, ascending.

    mass_ratio is mu = M / (rho A L), inertia_ratio is j = J / (rho A L^3); the frequency equation is

        1 + cos b cosh b + mu b (cos b sinh b - sin b cosh b) - j b^3 (sin b cosh b + cos b sinh b)
          + mu j b^4 (1 - cos b cosh b) = 0.

    Added tip inertia lowers every eigenvalue, so the n-th root lies below the clamped-free one (< n pi).  The
    equation divided by cosh b is scanned on a fine grid from b = 1e-3 to n pi + 1, each sign change is refined with
    brentq, and the first n roots are returned.  For mu = j = 0 these are the clamped-free roots.
    """
    _check_n_modes(n_modes)
    if mass_ratio < 0.0 or inertia_ratio < 0.0:
        raise ValueError(f"mass and inertia ratios must be non-negative, got {mass_ratio}, {inertia_ratio}")
    grid = np.arange(_SCAN_START, n_modes * np.pi + 1.0, _SCAN_STEP)
    values = _tip_mass_equation_scaled(grid, mass_ratio, inertia_ratio)
    if values[0] <= 0.0:
        raise ValueError(f"first root lies below b = {_SCAN_START}: mass ratio {mass_ratio} is too large")
    # Sign changes with zero counted as negative, so a root exactly on a grid point is bracketed once (brentq
    # returns an endpoint where the function vanishes).
    positive = values > 0.0
    brackets = np.flatnonzero(positive[:-1] != positive[1:])

    def scaled(b: float) -> float:
        return float(_tip_mass_equation_scaled(b, mass_ratio, inertia_ratio))

    roots = [brentq(scaled, grid[i], grid[i + 1], xtol=_XTOL, rtol=_RTOL) for i in brackets[:n_modes]]
    if len(roots) < n_modes:
        raise ValueError(f"found only {len(roots)} of {n_modes} roots below b = {grid[-1]:.3f}")
    return np.array(roots)


@dataclass(frozen=True, eq=False)
class ModeShapes:
    """Clamped beam modes phi_n(x) = scale_n [cosh z - cos z - sigma_n (sinh z - sin z)], z = roots_n x / L.

    length_m is L, roots are b_n = beta_n L, sigma the sigma_n coefficients and scale the c_n that make
    phi_n(L) = 1.  The evaluation methods take positions x in metres and return arrays of shape
    (n_modes, len(x)).
    """

    length_m: float
    roots: np.ndarray
    sigma: np.ndarray
    scale: np.ndarray

    @property
    def n_modes(self) -> int:
        return len(self.roots)

    def _arguments(self, x: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        k = self.roots / self.length_m
        return k[:, None], np.outer(k, np.atleast_1d(np.asarray(x, dtype=float)))

    def values(self, x: npt.ArrayLike) -> np.ndarray:
        """phi_n(x), shape (n_modes, len(x))."""
        _, z = self._arguments(x)
        s = self.sigma[:, None]
        return self.scale[:, None] * (np.cosh(z) - np.cos(z) - s * (np.sinh(z) - np.sin(z)))

    def slopes(self, x: npt.ArrayLike) -> np.ndarray:
        """d phi_n / dx at x (1/m for the unit tip value), shape (n_modes, len(x))."""
        k, z = self._arguments(x)
        s = self.sigma[:, None]
        return self.scale[:, None] * k * (np.sinh(z) + np.sin(z) - s * (np.cosh(z) - np.cos(z)))

    def curvatures(self, x: npt.ArrayLike) -> np.ndarray:
        """d^2 phi_n / dx^2 at x (1/m^2 for the unit tip value), shape (n_modes, len(x))."""
        k, z = self._arguments(x)
        s = self.sigma[:, None]
        return self.scale[:, None] * k**2 * (np.cosh(z) + np.cos(z) - s * (np.sinh(z) + np.sin(z)))


def mode_shapes(length_m: float, n_modes: int, mass_ratio: float = 0.0, inertia_ratio: float = 0.0) -> ModeShapes:
    """The first n_modes modes of a clamped beam of length length_m with tip mass and rotary inertia ratios.

    mass_ratio is mu = M / (rho A L) and inertia_ratio is j = J / (rho A L^3); the defaults give the clamped-free
    modes.  sigma_n comes from the tip shear condition (see the module docstring) and each mode is scaled to
    phi_n(L) = +1.
    """
    if length_m <= 0.0:
        raise ValueError(f"length must be positive, got {length_m}")
    if mass_ratio == 0.0 and inertia_ratio == 0.0:
        b = clamped_free_roots(n_modes)
    else:
        b = tip_mass_roots(n_modes, mass_ratio, inertia_ratio)
    ch, sh, c, s = np.cosh(b), np.sinh(b), np.cos(b), np.sin(b)
    sigma = (sh - s + mass_ratio * b * (ch - c)) / (ch + c + mass_ratio * b * (sh - s))
    tip = ch - c - sigma * (sh - s)
    return ModeShapes(length_m=float(length_m), roots=b, sigma=sigma, scale=1.0 / tip)


@dataclass(frozen=True, eq=False)
class ModalTable:
    """Modes tabulated at the Gauss-Legendre points of a body's span [0, L].

    x and weights have shape (n_points,), the weights sum to L, and an integral int f dx is approximated by
    sum(weights * f(x)).  phi, dphi and ddphi (shape (n_modes, n_points)) are the mode values, slopes and
    curvatures at x; phi_tip and dphi_tip (shape (n_modes,)) are the values and slopes at x = L; ``shapes`` the
    modes themselves (for values elsewhere on the span).
    """

    length_m: float
    x: np.ndarray
    weights: np.ndarray
    phi: np.ndarray
    dphi: np.ndarray
    ddphi: np.ndarray
    phi_tip: np.ndarray
    dphi_tip: np.ndarray
    shapes: ModeShapes

    @property
    def n_modes(self) -> int:
        return self.phi.shape[0]


def modal_table(shapes: ModeShapes, n_points: int) -> ModalTable:
    """Tabulate shapes at n_points Gauss-Legendre points mapped from [-1, 1] to [0, L]."""
    if n_points < 1:
        raise ValueError(f"n_points must be at least 1, got {n_points}")
    length = shapes.length_m
    nodes, weights = np.polynomial.legendre.leggauss(n_points)
    x = 0.5 * length * (nodes + 1.0)
    return ModalTable(
        length_m=length,
        x=x,
        weights=0.5 * length * weights,
        phi=shapes.values(x),
        dphi=shapes.slopes(x),
        ddphi=shapes.curvatures(x),
        phi_tip=shapes.values(length)[:, 0],
        dphi_tip=shapes.slopes(length)[:, 0],
        shapes=shapes,
    )


def modal_mass(
    table: ModalTable, mass_per_length: float, tip_mass: float = 0.0, tip_inertia: float = 0.0
) -> np.ndarray:
    """Modal mass M_ij = int rho A phi_i phi_j dx + M phi_i(L) phi_j(L) + J phi_i'(L) phi_j'(L), shape (n, n).

    mass_per_length is rho A (kg/m), tip_mass M (kg) and tip_inertia J (kg m^2, about the bending axis).
    """
    return (
        mass_per_length * (table.phi * table.weights) @ table.phi.T
        + tip_mass * np.outer(table.phi_tip, table.phi_tip)
        + tip_inertia * np.outer(table.dphi_tip, table.dphi_tip)
    )


def modal_stiffness(table: ModalTable, EI: float) -> np.ndarray:
    """Modal stiffness K_ij = EI int phi_i'' phi_j'' dx, shape (n, n); EI is the bending stiffness (N m^2)."""
    return EI * (table.ddphi * table.weights) @ table.ddphi.T


def geometric_stiffness_per_rate2(
    table: ModalTable, mass_per_length: float, hub_radius: float, tip_mass: float = 0.0
) -> np.ndarray:
    """Centrifugal stiffening per squared rotation rate, K_g1,ij = int P1(x) phi_i' phi_j' dx, shape (n, n).

    The beam root sits at hub_radius r from the rotation axis and points radially outwards; the axial tension per
    unit Omega^2 is P1(x) = rho A [r (L - x) + (L^2 - x^2) / 2] + M (r + L), so the geometric stiffness of a beam
    spinning at Omega_perp (the rate component perpendicular to the beam) is K_g = Omega_perp^2 K_g1 (Southwell).
    The centrifugal moment of a tip rotary inertia is not included.
    """
    length = table.length_m
    x = table.x
    tension = mass_per_length * (hub_radius * (length - x) + 0.5 * (length**2 - x**2)) + tip_mass * (
        hub_radius + length
    )
    return (table.dphi * (table.weights * tension)) @ table.dphi.T


def component_frequencies(
    M: np.ndarray,
    K: np.ndarray,
    Kg1: np.ndarray | None = None,
    rotor_speed: float = 0.0,
    in_plane: bool = False,
) -> np.ndarray:
    """Natural frequencies in Hz, ascending, of the modal model at a rotation speed rotor_speed (rad/s).

    M, K and Kg1 are the modal mass, stiffness and geometric stiffness per squared rate (Kg1 = None: no
    stiffening); W is rotor_speed.  Solves the generalized symmetric eigenproblem

        (K + W^2 Kg1 - [W^2 M if in_plane]) q = w^2 M q.

    For bending in the rotation plane (lag) of an inextensible beam the centrifugal force adds the softening
    -W^2 M, so that w_lag^2 = w_flap^2 (computed with the lag EI) - W^2.  That softening uses the whole mass
    matrix passed in, which is exact for a beam with a tip point mass; it also softens a tip rotary-inertia term
    J phi_i'(L) phi_j'(L), which a body turning about an axis parallel to the spin does not have.  Raises
    ValueError if the system is unstable (a negative w^2, e.g. in-plane without stiffening above the first
    frequency).
    """
    effective = np.array(K, dtype=float)
    if Kg1 is not None:
        effective = effective + rotor_speed**2 * Kg1
    if in_plane:
        effective = effective - rotor_speed**2 * M
    omega2 = eigh(effective, M, eigvals_only=True)
    if omega2[0] < 0.0:
        raise ValueError(f"unstable at rotor speed {rotor_speed} rad/s: lowest w^2 = {omega2[0]:.6g} rad^2/s^2")
    return np.sqrt(omega2) / (2.0 * np.pi)
