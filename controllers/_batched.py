"""Products over a batch of vectors that agree bit for bit with the one-vector products.

The lockstep path (:mod:`dip_env.bench.lockstep`) must give every trial exactly the force
the per-trial path gives it. A product written for the batch as one matrix
product (``E @ A.T``) is computed by a different BLAS kernel than the per-trial
``A @ e``, with another order of summation, so the two drift apart by rounding.
NumPy's stacked ``matmul`` instead calls, for each row, the same BLAS routine with
the same operands as the one-vector product (``gemv`` for matrix @ vector,
``dot`` for vector @ vector), so these helpers reproduce the per-trial results
exactly (``tests/test_batch.py`` checks it) while the loop over rows runs in C.
"""

from __future__ import annotations

import numpy as np

__all__ = ["matvec_rows", "dot_rows"]


def matvec_rows(A, E):
    """``A @ e`` for every row e of E.

    Parameters
    ----------
    A : ndarray, shape (m, n) or (B, m, n)
        One matrix for all rows, or one per row.
    E : ndarray, shape (B, n)

    Returns
    -------
    ndarray, shape (B, m)
    """
    return np.matmul(A, E[:, :, None])[:, :, 0]


def dot_rows(w, E):
    """``w @ e`` for every row e of E.

    Parameters
    ----------
    w : ndarray, shape (n,)
    E : ndarray, shape (B, n)

    Returns
    -------
    ndarray, shape (B,)
    """
    return np.matmul(E[:, None, :], w[:, None])[:, 0, 0]
