"""Symmetric positive-definite solves without allocation, compiled with numba.

``block_arrow_solve`` is what the integrator uses: the iteration matrix of the flexible XSF is a block arrow (each
rotor block, an arm with its two blades, couples only to itself and to the 6 rigid-body coordinates), and inside a
rotor block each blade direction (lag or flap of one blade) couples only to the arm, the rigid block and itself.  So
each blade direction is eliminated onto its arm and the rigid block, each arm onto the rigid block (Schur
complements) and the 6 x 6 rigid block is factored last; nothing fills in outside that pattern.  The cost is linear
in the number of bodies and cubic only in one body direction's modes, instead of n^3/6 for the dense factorisation.  ``cholesky_solve`` is the dense solve (the tests
check the block solve against it).  At this size a hand-written Cholesky is faster than ``np.linalg.solve`` inside numba, which copies and
allocates (../shared/reference/step-cost-measurements.md).
"""

from __future__ import annotations

import math

import numpy as np
from .jit import generic_kernel, kernel


@generic_kernel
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


@generic_kernel
def _eliminate(a, b, o, p, n0, pa, npa):
    """Eliminate the leaf block [o, o+p) onto its parents (rigid columns [0, n0) and hub columns [pa, pa+npa)).

    With A_ll = L L^T: X = L^-1 A_l,parents and y = L^-1 b_l overwrite A_l,parents and b_l (row by row, so the
    inner loops run along rows), then A_parents -= X^T X (lower triangle) and b_parents -= X^T y.  Returns False if
    A_ll is not positive definite.
    """
    if not _factor(a, o, p):
        return False
    for i in range(o, o + p):
        for k in range(o, i):
            lik = a[i, k]
            for c in range(n0):
                a[i, c] -= lik * a[k, c]
            for c in range(pa, pa + npa):
                a[i, c] -= lik * a[k, c]
            b[i] -= lik * b[k]
        inv = 1.0 / a[i, i]
        for c in range(n0):
            a[i, c] *= inv
        for c in range(pa, pa + npa):
            a[i, c] *= inv
        b[i] *= inv
    for m in range(o, o + p):  # the lower triangle of X^T X over the parents: rigid-rigid, hub-rigid, hub-hub
        for ci in range(n0):
            xi = a[m, ci]
            for ck in range(ci + 1):
                a[ci, ck] -= xi * a[m, ck]
            b[ci] -= xi * b[m]
        for ci in range(pa, pa + npa):
            xi = a[m, ci]
            for ck in range(n0):
                a[ci, ck] -= xi * a[m, ck]
            for ck in range(pa, ci + 1):
                a[ci, ck] -= xi * a[m, ck]
            b[ci] -= xi * b[m]
    return True


@generic_kernel
def _back_substitute(a, b, o, p, n0, pa, npa):
    """x_l = L^-T (y_l - X x_parents) for the leaf block [o, o+p), once its parents are solved."""
    for m in range(o, o + p):
        s = 0.0
        for c in range(n0):
            s += a[m, c] * b[c]
        for c in range(pa, pa + npa):
            s += a[m, c] * b[c]
        b[m] -= s
    _backward_vec(a, o, p, b)


@generic_kernel
def _forward_vec(a, o, n, b):
    """b[o:o+n] = L^-1 b[o:o+n]."""
    for i in range(o, o + n):
        s = b[i]
        for k in range(o, i):
            s -= a[i, k] * b[k]
        b[i] = s / a[i, i]


@generic_kernel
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


@generic_kernel
def block_arrow_solve(a: np.ndarray, b: np.ndarray, nb: int, n_hub: int, leaf: int, leaf2: int) -> bool:
    """Solve A x = b in place for SPD A with a nested block-arrow pattern, eliminating the small blocks first.

    A: a 6 x 6 rigid block, then (n - 6) / nb rotor blocks of size nb, each coupled only to the rigid block and
    itself.  Inside a rotor block the first ``n_hub`` coordinates (the arm) couple to all of it; the rest are leaf
    blocks, alternately of size ``leaf`` and ``leaf2`` (a blade's lag and flap directions), coupled only to the hub
    and the rigid block, not to each other.  Elimination order: each leaf onto its hub and the rigid block, each hub
    onto the rigid block, the rigid block last (Schur complements, ``_eliminate``), so nothing fills in outside the
    pattern.  Only the lower triangle of the pattern is read; other entries are ignored (taken as zero).
    ``leaf + leaf2 = 0`` treats each rotor block as one dense block.  Returns False if A is not positive definite.
    """
    n = b.shape[0]
    n0 = min(n, 6)
    blocks = (n - n0) // nb if nb > 0 else 0
    pair = leaf + leaf2
    if pair <= 0:
        n_hub = nb
    n_pairs = (nb - n_hub) // pair if pair > 0 else 0
    for r in range(blocks):
        o = n0 + r * nb
        for lp in range(n_pairs):
            first = o + n_hub + lp * pair
            if not _eliminate(a, b, first, leaf, n0, o, n_hub):
                return False
            if not _eliminate(a, b, first + leaf, leaf2, n0, o, n_hub):
                return False
        if not _eliminate(a, b, o, n_hub, n0, o, 0):
            return False
    if not _factor(a, 0, n0):
        return False
    _forward_vec(a, 0, n0, b)
    _backward_vec(a, 0, n0, b)
    for r in range(blocks):
        o = n0 + r * nb
        _back_substitute(a, b, o, n_hub, n0, o, 0)
        for lp in range(n_pairs):
            first = o + n_hub + lp * pair
            _back_substitute(a, b, first, leaf, n0, o, n_hub)
            _back_substitute(a, b, first + leaf, leaf2, n0, o, n_hub)
    return True
