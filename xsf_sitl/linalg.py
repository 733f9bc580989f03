"""Symmetric positive-definite solves without allocation, compiled with numba.

``block_arrow_solve`` is what the integrator uses: the iteration matrix of the flexible XSF is a block arrow (each
rotor block, an arm with its two blades, couples only to itself and to the 6 rigid-body coordinates), so each rotor
block is factored and eliminated onto the 6 x 6 rigid block (Schur complement) and no fill-in appears outside the
arrow: 4 (n_r^3/6 + 6 n_r^2 + 36 n_r) flops instead of n^3/6 for the dense factorisation (n_r per rotor block),
linear in the number of rotors and cubic only in the rotor block.  ``cholesky_solve`` is the dense solve, kept as its
reference.  At this size a hand-written Cholesky is faster than ``np.linalg.solve`` inside numba, which copies and
allocates (../shared/reference/step-cost-measurements.md).
"""

from __future__ import annotations

import math

import numpy as np
from .jit import kernel


@kernel
def _factor(a, o, n):
    """Cholesky factor L of the SPD block A[o:o+n, o:o+n] (lower triangle read) into that lower triangle.

    Returns False if a pivot is not positive (A not positive definite)."""
    for j in range(o, o + n):
        d = a[j, j]
        for k in range(o, j):
            d -= a[j, k] * a[j, k]
        if not d > 0.0:
            return False
        d = math.sqrt(d)
        a[j, j] = d
        inv = 1.0 / d
        for i in range(j + 1, o + n):
            s = a[i, j]
            for k in range(o, j):
                s -= a[i, k] * a[j, k]
            a[i, j] = s * inv
    return True


@kernel
def _forward_coupling(a, o, n, n0, b):
    """A[o:o+n, 0:n0] = L^-1 A[o:o+n, 0:n0] and b[o:o+n] = L^-1 b[o:o+n], L the factor in A[o:o+n, o:o+n].

    Row by row, so that the inner loops run along contiguous rows of the coupling block."""
    for i in range(o, o + n):
        for k in range(o, i):
            lik = a[i, k]
            for c in range(n0):
                a[i, c] -= lik * a[k, c]
            b[i] -= lik * b[k]
        inv = 1.0 / a[i, i]
        for c in range(n0):
            a[i, c] *= inv
        b[i] *= inv


@kernel
def _forward_vec(a, o, n, b):
    """b[o:o+n] = L^-1 b[o:o+n]."""
    for i in range(o, o + n):
        s = b[i]
        for k in range(o, i):
            s -= a[i, k] * b[k]
        b[i] = s / a[i, i]


@kernel
def _backward_vec(a, o, n, b):
    """b[o:o+n] = L^-T b[o:o+n]."""
    for i in range(o + n - 1, o - 1, -1):
        s = b[i]
        for k in range(i + 1, o + n):
            s -= a[k, i] * b[k]
        b[i] = s / a[i, i]


@kernel
def cholesky_solve(a: np.ndarray, b: np.ndarray, n: int) -> bool:
    """Solve A x = b for symmetric positive-definite A (n x n leading block) in place.

    A's lower triangle is overwritten by its Cholesky factor L (A = L L^T), b by x.  Returns False if A is not
    positive definite (a pivot <= 0), leaving the arrays undefined.
    """
    if not _factor(a, 0, n):
        return False
    _forward_vec(a, 0, n, b)
    _backward_vec(a, 0, n, b)
    return True


@kernel
def block_arrow_solve(a: np.ndarray, b: np.ndarray, nb: int) -> bool:
    """Solve A x = b in place for SPD A = [[A_00, A_r0^T], [A_r0, diag(A_rr)]]: a 6 x 6 first block, then
    (n - 6) / nb diagonal blocks of size nb, each coupled only to the first (the rigid block eliminated last).

    Only the lower triangle of the arrow is read: A[0:6, 0:6], each block's A[o:o+nb, 0:6] and lower triangle of
    A[o:o+nb, o:o+nb]; entries outside the arrow are ignored (taken as zero).  Per block, with A_rr = L_r L_r^T:
    X_r = L_r^-1 A_r0 and y_r = L_r^-1 b_r overwrite A_r0 and b_r; then A_00 - sum X_r^T X_r = L_0 L_0^T gives x_0 from
    b_0 - sum X_r^T y_r, and x_r = L_r^-T (y_r - X_r x_0).  Returns False if A is not positive definite.
    """
    n = b.shape[0]
    n0 = 6 if n > 6 else n
    blocks = (n - n0) // nb if nb > 0 else 0
    for r in range(blocks):
        o = n0 + r * nb
        if not _factor(a, o, nb):
            return False
        _forward_coupling(a, o, nb, n0, b)
        for m in range(o, o + nb):  # Schur complement onto the rigid block (lower triangle) and its right-hand side
            for i in range(n0):
                xi = a[m, i]
                for k in range(i + 1):
                    a[i, k] -= xi * a[m, k]
                b[i] -= xi * b[m]
    if not _factor(a, 0, n0):
        return False
    _forward_vec(a, 0, n0, b)
    _backward_vec(a, 0, n0, b)
    for r in range(blocks):
        o = n0 + r * nb
        for m in range(o, o + nb):
            s = 0.0
            for c in range(n0):
                s += a[m, c] * b[c]
            b[m] -= s
        _backward_vec(a, o, nb, b)
    return True
