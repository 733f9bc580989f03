"""Beam component modes against published references (/work/shared/reference/beam-references.md)."""

import numpy as np
import pytest

from xsf_sitl.dynamics.beam import (
    ModalTable,
    clamped_free_roots,
    component_frequencies,
    geometric_stiffness_per_rate2,
    modal_mass,
    modal_stiffness,
    modal_table,
    mode_shapes,
    tip_mass_roots,
)

# Blade of the ISSUE: rho A (kg/m), length (m), EI (N m^2); 16 Gauss points as the simulator uses.
RHO_A = 0.06
LENGTH = 0.1
EI = 0.01533
N_POINTS = 16
OMEGA_REF = np.sqrt(EI / (RHO_A * LENGTH**4))  # rad/s; w = (bL)^2 OMEGA_REF, w_bar = w / OMEGA_REF

CLAMPED_FREE = np.array([1.87510407, 4.69409113, 7.85475744])  # b_n L, published to 8 decimals

# mu -> (b1 L, b2 L, b3 L) for j = 0, published to 5 decimals
TIP_MASS_TABLE = {
    0.1: (1.72274, 4.39952, 7.45106),
    0.5: (1.41996, 4.11113, 7.19034),
    1.0: (1.24792, 4.03114, 7.13413),
    2.0: (1.07620, 3.98257, 7.10265),
    5.0: (0.87002, 3.94998, 7.08254),
}
TIP_INERTIA_CASE = (1.0, 0.01, (1.24245, 3.63862, 5.66300))  # mu, j, (b1 L, b2 L, b3 L)

# Rotating cantilever, T -> first flap w_bar for hub ratio d = 0, published to 5 decimals
ROTATING_FLAP1 = {1.0: 3.68165, 2.0: 4.13732, 5.0: 6.44954, 10.0: 11.20233, 12.0: 13.17015}
ROTATING_FLAP1_HUB = (0.1, 10.0, 11.85780)  # d, T, w_bar
ROTATING_FLAP2 = (10.0, 33.6404)  # T, second flap w_bar (d = 0)
# Southwell slope d w_bar^2 / d T^2 at T -> 0 is A_n + d B_n, published to 5 decimals
SOUTHWELL_A = np.array([1.19334, 6.47822, 17.85952])
SOUTHWELL_B = np.array([1.57088, 8.64714, 24.95211])
# The reference rounding (half a unit of the last digit, < 2e-6 relative) allows the Ritz upper bound to be
# crossed by this much.
ROUNDING = 2e-6


def _blade_model(
    n_modes: int, mass_ratio: float = 0.0, inertia_ratio: float = 0.0
) -> tuple[np.ndarray, np.ndarray, ModalTable]:
    table = modal_table(mode_shapes(LENGTH, n_modes, mass_ratio, inertia_ratio), N_POINTS)
    tip_mass = mass_ratio * RHO_A * LENGTH
    tip_inertia = inertia_ratio * RHO_A * LENGTH**3
    return modal_mass(table, RHO_A, tip_mass, tip_inertia), modal_stiffness(table, EI), table


def _nondimensional(frequencies_hz: np.ndarray) -> np.ndarray:
    return 2.0 * np.pi * frequencies_hz / OMEGA_REF


def _rotating_flap(n_modes: int, hub_ratio: float, T: float, in_plane: bool = False) -> np.ndarray:
    M, K, table = _blade_model(n_modes)
    Kg1 = geometric_stiffness_per_rate2(table, RHO_A, hub_ratio * LENGTH)
    return _nondimensional(component_frequencies(M, K, Kg1, T * OMEGA_REF, in_plane))


def test_clamped_free_roots() -> None:
    # 1e-7: the root finder resolves b to ~1e-14; the published roots are rounded to 8 decimals (5e-9).
    np.testing.assert_allclose(clamped_free_roots(3), CLAMPED_FREE, rtol=0, atol=1e-7)


def test_tip_mass_roots_reduce_to_clamped_free() -> None:
    # Same equation for mu = j = 0, only bracketed differently: agreement to brentq's resolution.
    np.testing.assert_allclose(tip_mass_roots(4, 0.0, 0.0), clamped_free_roots(4), rtol=0, atol=1e-12)


@pytest.mark.parametrize("mu", sorted(TIP_MASS_TABLE))
def test_tip_mass_roots_table(mu: float) -> None:
    # 1e-5: the table is rounded to 5 decimals (half a unit is 5e-6); observed deviations are below 5e-6.
    np.testing.assert_allclose(tip_mass_roots(3, mu, 0.0), TIP_MASS_TABLE[mu], rtol=0, atol=1e-5)


def test_tip_mass_roots_with_rotary_inertia() -> None:
    mu, j, expected = TIP_INERTIA_CASE
    # 1e-5: 5-decimal table, as above.
    np.testing.assert_allclose(tip_mass_roots(3, mu, j), expected, rtol=0, atol=1e-5)


@pytest.mark.parametrize("n_modes", [2, 3, 4])
def test_clamped_free_component_frequencies(n_modes: int) -> None:
    M, K, _ = _blade_model(n_modes)
    frequencies = component_frequencies(M, K)
    expected = CLAMPED_FREE[:2] ** 2 * OMEGA_REF / (2.0 * np.pi)
    # The ISSUE requires 0.5 % on the first two modes.  The shape functions are the exact eigenfunctions, so the
    # Ritz result is exact up to quadrature (~1e-14); what remains is the 8-decimal rounding of the published
    # b_n L, < 6e-9 relative in (b L)^2, hence 1e-8.
    np.testing.assert_allclose(frequencies[:2], expected, rtol=1e-8)
    # Orthogonality and the classical modal mass: with phi(L) = 1, int phi_n^2 dx = L / 4 for every
    # clamped-free mode (int = L for the tip value 2).  1e-10: quadrature and cancellation in mode 4.
    np.testing.assert_allclose(M, np.eye(n_modes) * RHO_A * LENGTH / 4.0, rtol=0, atol=1e-10 * RHO_A * LENGTH)
    # K diagonal too: off-diagonal terms relative to sqrt(K_ii K_jj) (the cancellation grows with b_n).
    correlation = K / np.sqrt(np.outer(np.diag(K), np.diag(K)))
    np.testing.assert_allclose(correlation, np.eye(n_modes), rtol=0, atol=1e-10)


def test_tip_mass_component_frequencies() -> None:
    M, K, _ = _blade_model(3, mass_ratio=1.0)
    b = np.sqrt(_nondimensional(component_frequencies(M, K)))
    # Shapes with the same mu are the exact eigenfunctions, so the Ritz result is exact; 1e-5 absolute on b
    # covers the 5-decimal rounding of the table (well inside the 0.1 % asked for).
    np.testing.assert_allclose(b[:2], TIP_MASS_TABLE[1.0][:2], rtol=0, atol=1e-5)


def test_tip_inertia_component_frequencies() -> None:
    mu, j, expected = TIP_INERTIA_CASE
    M, K, _ = _blade_model(3, mass_ratio=mu, inertia_ratio=j)
    b = np.sqrt(_nondimensional(component_frequencies(M, K)))
    # Exact eigenfunctions including the tip rotary inertia in the modal mass: 5-decimal table rounding.
    np.testing.assert_allclose(b, expected, rtol=0, atol=1e-5)


@pytest.mark.parametrize("hub_ratio", [0.0, 0.1, 1.0])
def test_southwell_coefficients(hub_ratio: float) -> None:
    M, _, table = _blade_model(3)
    Kg1 = geometric_stiffness_per_rate2(table, RHO_A, hub_ratio * LENGTH)
    # The clamped-free modes are the exact eigenvectors at rest, so first-order perturbation gives the slope
    # d w^2 / d W^2 = Kg1_nn / M_nn exactly (= d w_bar^2 / d T^2).  1e-5 absolute: 5-decimal table rounding
    # (observed <= 5e-6).
    slope = np.diag(Kg1) / np.diag(M)
    np.testing.assert_allclose(slope, SOUTHWELL_A + hub_ratio * SOUTHWELL_B, rtol=0, atol=1e-5 * (1 + hub_ratio))


@pytest.mark.parametrize("T", sorted(ROTATING_FLAP1))
def test_rotating_flap_first_mode(T: float) -> None:
    w_bar = _rotating_flap(2, 0.0, T)[0]
    reference = ROTATING_FLAP1[T]
    # Rayleigh-Ritz is an upper bound; 2 %: two-mode truncation of the stiffened shape, observed 0.6 % at T = 10
    # (11.270 vs 11.202, as the reference notes) and 0.8 % at T = 12.
    assert reference * (1.0 - ROUNDING) <= w_bar <= reference * 1.02


def test_rotating_flap_first_mode_with_hub() -> None:
    d, T, reference = ROTATING_FLAP1_HUB
    w_bar = _rotating_flap(2, d, T)[0]
    # Upper bound; 2 %: two-mode truncation, observed 0.7 %.
    assert reference * (1.0 - ROUNDING) <= w_bar <= reference * 1.02


def test_rotating_flap_second_mode() -> None:
    T, reference = ROTATING_FLAP2
    w_bar = _rotating_flap(3, 0.0, T)[1]
    # Upper bound; 2 %: three-mode truncation, observed 0.3 %.
    assert reference * (1.0 - ROUNDING) <= w_bar <= reference * 1.02


@pytest.mark.parametrize("T", [1.0, 2.0, 5.0, 10.0, 12.0])
def test_lag_is_flap_shifted_by_rotation_rate(T: float) -> None:
    flap = _rotating_flap(2, 0.0, T)
    lag = _rotating_flap(2, 0.0, T, in_plane=True)
    # w_lag^2 = w_flap^2 - W^2 holds exactly for the same matrices (the shift -W^2 M moves every eigenvalue by
    # -W^2); 1e-9 relative to w_flap^2 is rounding in the eigensolver.
    np.testing.assert_allclose(lag**2, flap**2 - T**2, rtol=0, atol=1e-9 * flap[-1] ** 2)


@pytest.mark.parametrize("T", [1.0, 2.0, 5.0])
def test_lag_against_reference(T: float) -> None:
    lag = _rotating_flap(2, 0.0, T, in_plane=True)[0]
    reference = np.sqrt(ROTATING_FLAP1[T] ** 2 - T**2)
    # 2 %: two-mode truncation, observed 0.34 % at T = 5.  Not at T >= 10: w_lag^2 is the small difference
    # w_flap^2 - T^2, which amplifies the 0.6 % flap overestimate to 3 % in w_lag at T = 10 (5 % at T = 12).
    assert reference * (1.0 - ROUNDING) <= lag <= reference * 1.02


@pytest.mark.parametrize("mu, j", [(0.0, 0.0), (1.0, 0.0), (1.0, 0.01), (5.0, 0.2)])
def test_shape_boundary_conditions(mu: float, j: float) -> None:
    n_modes = 4
    shapes = mode_shapes(LENGTH, n_modes, mu, j)
    b = shapes.roots
    k = b / LENGTH
    span = np.linspace(0.0, LENGTH, 201)
    # Per-mode scales for relative checks: the largest |phi''| on the span, times k for phi'''.
    curvature_scale = np.abs(shapes.curvatures(span)).max(axis=1)
    shear_scale = k * curvature_scale
    # phi'''(L) from a 4th-order one-sided difference of the curvatures (h = L / 1000: truncation ~(k h)^4 / 5,
    # < 3e-9 relative for mode 4, rounding ~1e-12).
    h = 1e-3 * LENGTH
    c = shapes.curvatures(LENGTH - h * np.arange(5))
    d3_tip = (25 * c[:, 0] - 48 * c[:, 1] + 36 * c[:, 2] - 16 * c[:, 3] + 3 * c[:, 4]) / (12 * h)
    phi_tip = shapes.values(LENGTH)[:, 0]
    slope_tip = shapes.slopes(LENGTH)[:, 0]
    curvature_tip = shapes.curvatures(LENGTH)[:, 0]

    # Normalisation phi(L) = +1 and clamped root phi(0) = phi'(0) = 0, to rounding.
    np.testing.assert_allclose(phi_tip, 1.0, rtol=0, atol=1e-12)
    assert np.all(np.abs(shapes.values(0.0)[:, 0]) <= 1e-12)
    assert np.all(np.abs(shapes.slopes(0.0)[:, 0]) <= 1e-12 * k)
    # Tip conditions to 1e-8 relative (rounding of the hyperbolic terms and the difference formula, <= 3e-9).
    # Moment balance EI phi''(L) = J w^2 phi'(L) with w^2 = k^4 EI / (rho A), i.e. phi''(L) = j L^3 k^4 phi'(L).
    moment_residual = curvature_tip - j * LENGTH**3 * k**4 * slope_tip
    assert np.all(np.abs(moment_residual) <= 1e-8 * curvature_scale)
    # Shear balance EI phi'''(L) = -M w^2 phi(L), i.e. phi'''(L) = -mu L k^4 phi(L).
    shear_residual = d3_tip + mu * LENGTH * k**4 * phi_tip
    assert np.all(np.abs(shear_residual) <= 1e-8 * shear_scale)
    if mu == 0.0 and j == 0.0:
        # Free end phi''(L) = phi'''(L) = 0 and the classical sigma_n.
        assert np.all(np.abs(curvature_tip) <= 1e-8 * curvature_scale)
        assert np.all(np.abs(d3_tip) <= 1e-8 * shear_scale)
        sigma = (np.cosh(b) + np.cos(b)) / (np.sinh(b) + np.sin(b))
        np.testing.assert_allclose(shapes.sigma, sigma, rtol=1e-12)


def test_modal_table_quadrature() -> None:
    shapes = mode_shapes(LENGTH, 3)
    table = modal_table(shapes, N_POINTS)
    # Gauss-Legendre weights sum to the span; nodes lie inside it; tip values are phi(L) = 1 and phi'(L).
    assert table.weights.sum() == pytest.approx(LENGTH, rel=1e-14)
    assert np.all((table.x > 0.0) & (table.x < LENGTH))
    np.testing.assert_allclose(table.phi, shapes.values(table.x), rtol=0, atol=1e-14)
    np.testing.assert_allclose(table.phi_tip, 1.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(table.dphi_tip, shapes.slopes(LENGTH)[:, 0], rtol=1e-14)


def test_static_tip_deflection() -> None:
    force = 1.0
    _, K, table = _blade_model(2)
    q = np.linalg.solve(K, force * table.phi_tip)
    ratio = table.phi_tip @ q / (force * LENGTH**3 / (3.0 * EI))
    # With phi_n(L) = 1 the modal flexibility is 4 L^3 / (EI b_n^4), so the exact series is
    # 12 sum b_n^-4 = 1 and two modes give 12 (b_1^-4 + b_2^-4) = 0.99541 (-0.46 %, not the 0.3 % estimated).
    # Against the published roots: 8-decimal rounding gives < 1e-8 relative, hence 1e-7.
    assert ratio == pytest.approx(12.0 * np.sum(CLAMPED_FREE[:2] ** -4.0), rel=1e-7)
    # Against F L^3 / (3 EI): the truncation only removes positive flexibility terms, so the Ritz deflection is
    # low by the omitted 0.46 %; 0.5 % is the tightest round bound above it.
    assert 1.0 - 5e-3 <= ratio <= 1.0
