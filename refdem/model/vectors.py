"""Row-wise helpers on arrays of 3-vectors, shared by the geometry and the laws.

Shapes: (n, 3) arrays of vectors (or (..., n, 3)), (n,) of scalars. Plain
NumPy, faster than the general functions for these shapes (measured in
docs/performance.md), with the same values.
"""

from __future__ import annotations

import numpy as np


def dot(a, b):
    """Row-wise dot product of (n, 3) arrays (column products: faster than einsum here)."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def cross(a, b):
    """Row-wise cross product of (n, 3) arrays (np.cross without its per-call overhead)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(np.shape(a), np.shape(b)))
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


def take(a, idx):
    """a[idx] along the first axis: np.take is several times faster than fancy indexing
    for (n, 3) row gathers in NumPy 2 (measured in docs/performance.md); same values."""
    return np.take(a, idx, axis=0)
