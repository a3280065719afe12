"""Separated Hermite-Simpson collocation on a uniform mesh, shared by the direct solver and re-planning.

On K intervals of length h the unknowns are the node states X_k and controls U_k
and the midpoint values X_m, U_m; with f_k = f(X_k, U_k) and f_m = f(X_m, U_m)

    X_m     = (X_k + X_{k+1}) / 2 + h/8 (f_k - f_{k+1}),
    X_{k+1} = X_k + h/6 (f_k + 4 f_m + f_{k+1}),
    J       = sum_k h/6 (0.5 U_k^2 + 2 U_m^2 + 0.5 U_{k+1}^2),

fourth-order accurate. The decision vector is [vec(X), U, vec(Xm), Um].
"""

from __future__ import annotations

import casadi as ca
import numpy as np

__all__ = ["HermiteSimpsonMesh"]


class HermiteSimpsonMesh:
    """The unknowns, defects and effort quadrature for one state size and mesh.

    Parameters
    ----------
    n_state : int
        n, the state dimension.
    n_intervals : int
        K, the number of intervals (>= 2).

    Attributes
    ----------
    X, U, Xm, Um : casadi.MX, shapes (n, K+1), (1, K+1), (n, K), (1, K)
        The symbolic unknowns.
    w : casadi.MX
        The decision vector they stack into.
    """

    def __init__(self, n_state: int, n_intervals: int):
        if int(n_intervals) != n_intervals or n_intervals < 2:
            raise ValueError(f"n_intervals must be an integer >= 2, got {n_intervals!r}")
        self.n_state = n = int(n_state)
        self.n_intervals = K = int(n_intervals)
        self.X = ca.MX.sym("X", n, K + 1)
        self.U = ca.MX.sym("U", 1, K + 1)
        self.Xm = ca.MX.sym("Xm", n, K)
        self.Um = ca.MX.sym("Um", 1, K)
        self.w = ca.vertcat(ca.vec(self.X), ca.vec(self.U), ca.vec(self.Xm), ca.vec(self.Um))
        self.sizes = (n * (K + 1), K + 1, n * K, K)

    def defects(self, F, Fm, h):
        """Simpson and midpoint defects (each n x K) for node and midpoint derivatives F, Fm."""
        X, Xm = self.X, self.Xm
        mid = Xm - (0.5 * (X[:, :-1] + X[:, 1:]) + h / 8 * (F[:, :-1] - F[:, 1:]))
        simpson = X[:, 1:] - X[:, :-1] - h / 6 * (F[:, :-1] + 4 * Fm + F[:, 1:])
        return simpson, mid

    def effort(self, h):
        """Simpson quadrature of int 0.5 u^2 dt (N^2 s)."""
        U, Um = self.U, self.Um
        return h / 6 * ca.sum2(0.5 * U[:, :-1] ** 2 + 2 * Um ** 2 + 0.5 * U[:, 1:] ** 2)

    def pack(self, X, U, Xm, Um) -> np.ndarray:
        """Numeric decision vector from arrays shaped as the symbols."""
        return np.concatenate([X.T.ravel(), U, Xm.T.ravel(), Um])

    def unpack(self, w):
        """(X, U, Xm, Um) as arrays from a numeric decision vector."""
        n, K = self.n_state, self.n_intervals
        a, b, c, _ = self.sizes
        w = np.asarray(w, float).ravel()
        return (w[:a].reshape(K + 1, n).T, w[a:a + b], w[a + b:a + b + c].reshape(K, n).T,
                w[a + b + c:])

    def node_rows(self, component: int) -> np.ndarray:
        """Indices in ``w`` of one state component at every node and midpoint."""
        n = self.n_state
        a, b, c, _ = self.sizes
        return np.concatenate([np.arange(component, a, n), a + b + np.arange(component, c, n)])

    def control_rows(self) -> np.ndarray:
        """Indices in ``w`` of the controls at every node and midpoint."""
        a, b, c, d = self.sizes
        return np.concatenate([np.arange(a, a + b), np.arange(a + b + c, a + b + c + d)])

    def node_state_slice(self, k: int) -> slice:
        """Slice of ``w`` holding the state at node k."""
        n = self.n_state
        return slice(n * k, n * (k + 1))

    @staticmethod
    def interleave(t_nodes, X, U, Xm, Um):
        """Samples at nodes and midpoints in time order.

        Returns
        -------
        t : ndarray, shape (2K+1,)
        x : ndarray, shape (2K+1, n)
        u : ndarray, shape (2K+1,)
        """
        K = Xm.shape[1]
        t_all = np.empty(2 * K + 1)
        t_all[0::2], t_all[1::2] = t_nodes, 0.5 * (t_nodes[:-1] + t_nodes[1:])
        x_all = np.empty((X.shape[0], 2 * K + 1))
        x_all[:, 0::2], x_all[:, 1::2] = X, Xm
        u_all = np.empty(2 * K + 1)
        u_all[0::2], u_all[1::2] = U, Um
        return t_all, x_all.T, u_all
