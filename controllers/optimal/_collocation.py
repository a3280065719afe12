"""Gauss-Legendre collocation for two-point boundary value problems, solved by damped Newton.

The fast engine behind :mod:`controllers.optimal.indirect` and :mod:`controllers.optimal.inversion`
(scipy's ``solve_bvp`` stays available there as the cross-check). It solves

    y'(t) = F(t, y, p),      A y(0) + B y(T) + P p = c,

y of size n, p of size n_p (unknown parameters), with n + n_p linear boundary
conditions. On a mesh 0 = t_0 < ... < t_K = T, y is a polynomial of degree s on
every interval, continuous at the nodes, through the node value Y_k and the
values Y_kj at the s Gauss-Legendre points t_kj = t_k + h_k tau_j, and it meets
the ODE exactly at those points:

    sum_r C[r, j] V_kr - h_k F(t_kj, Y_kj, p) = 0     (V_k0 = Y_k, V_kj = Y_kj),
    Y_{k+1} - sum_r E[r] V_kr = 0                     (continuity),

with C[r, j] = l_r'(tau_j), E[r] = l_r(1) for the Lagrange basis l_r on
(0, tau_1, ..., tau_s). This is the s-stage Gauss method: order 2s at the nodes,
stage order s. The Newton Jacobian is the constant sparse matrix of the linear
terms plus n x n (and n x n_p) blocks h_k dF/dy, h_k dF/dp at the collocation
points. Every Newton system is condensed: the collocation unknowns Y_kj of each
interval are eliminated with its dense (n s) x (n s) block (one LAPACK LU per
interval, all of them in one compiled loop: :mod:`controllers.optimal._lapack_batch`),
which leaves a sparse system in the node values Y_k and p alone, assembled into a
fixed pattern and factorised by LAPACK's band LU when the boundary conditions are
separated and there are no parameters (then it is a band matrix), else by SuperLU.
Components with a constant Jacobian row (``linear_rows``: q' = v) are eliminated
from the blocks beforehand, exactly (:mod:`controllers.optimal._elimination`), and
with the right-hand side as a CasADi expression (``rhs_expression``) the residuals,
Jacobians and the per-interval pieces of every step are compiled loops over the mesh
(:mod:`controllers.optimal._interval_kernels`).
Newton is damped by the affine-invariant natural monotonicity test (as in
scipy's ``solve_bvp``); a factorisation is reused (chord steps) while the
iteration contracts fast, and a mesh that will be refined is only solved to a
loose tolerance.

Accuracy is judged on the dense solution the way ``solve_bvp`` does: the RMS
over each interval of the relative ODE residual (y' - F) / (1 + |F|) (summed
over components, Gauss quadrature with s + 3 points, none of them a collocation
point); intervals above the tolerance are split and the problem re-solved from
the interpolated solution.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg.lapack import dgbtrf, dgbtrs
from scipy.sparse import csc_matrix
from scipy.sparse.linalg import splu

from controllers.optimal._elimination import StageElimination
from controllers.optimal._interval_kernels import ResidualKernels
from controllers.optimal._lapack_batch import BlockFactors, band_layout, factorize_blocks

__all__ = ["GaussCollocation", "CollocationResult", "gauss_points"]

#: Newton stops where its relative residual stalls (:data:`STALLED_STEPS` steps without
#: halving) below this times ``newton_tol``: its round-off floor (costates of thousands).
ROUND_OFF_GATE = 1e3
STALLED_STEPS = 3


def gauss_points(s: int):
    """Gauss-Legendre nodes and weights on [0, 1], shapes (s,)."""
    x, w = np.polynomial.legendre.leggauss(s)
    return 0.5 * (x + 1.0), 0.5 * w


class _Basis:
    """Lagrange basis on (0, tau_1..tau_s): values and derivatives at any sigma in [0, 1]."""

    def __init__(self, s: int):
        self.s = s
        self.tau, _ = gauss_points(s)
        self.nodes = np.concatenate([[0.0], self.tau])
        vander = np.vander(self.nodes, s + 1, increasing=True)  # (s+1, s+1): nodes^q
        # l_r(sigma) = sum_q coeffs[q, r] sigma^q
        self.coeffs = np.linalg.inv(vander)
        q = np.arange(s + 1)
        self.dcoeffs = (self.coeffs * q[:, None])[1:]  # derivative coefficients, (s, s+1)

    def values(self, sigma):
        """l_r(sigma), shape (m, s+1)."""
        sigma = np.asarray(sigma, float)
        return np.vander(sigma, self.s + 1, increasing=True) @ self.coeffs

    def derivatives(self, sigma):
        """l_r'(sigma), shape (m, s+1)."""
        sigma = np.asarray(sigma, float)
        return np.vander(sigma, self.s, increasing=True) @ self.dcoeffs


@dataclass
class CollocationResult:
    """A collocation solution with its dense interpolant and diagnostics.

    Attributes
    ----------
    mesh : ndarray, shape (K+1,)
        Interval ends (s).
    values : ndarray, shape (K, s+1, n)
        V_kr: node value (r = 0) and collocation-point values of every interval.
    end : ndarray, shape (n,)
        y(T).
    p : ndarray, shape (n_p,)
        Unknown parameters.
    rms_residuals : ndarray, shape (K,)
        Relative RMS ODE residual of the dense solution on every interval.
    converged : bool
        Newton converged and every interval met the tolerance.
    message : str
    newton_iterations : int
        Newton steps, total over all meshes.
    jacobian_evaluations : int
        Jacobian evaluations and factorisations, total (the other steps reuse one).
    meshes : list of int
        Number of intervals of every mesh tried.
    """

    mesh: np.ndarray
    values: np.ndarray
    end: np.ndarray
    p: np.ndarray
    rms_residuals: np.ndarray
    converged: bool
    message: str
    newton_iterations: int
    jacobian_evaluations: int = 0
    meshes: list = field(default_factory=list)
    basis: _Basis = field(default=None, repr=False)

    @property
    def max_residual(self) -> float:
        return float(np.max(self.rms_residuals)) if self.rms_residuals.size else float("nan")

    def _locate(self, t):
        t = np.clip(np.asarray(t, float), self.mesh[0], self.mesh[-1])
        k = np.clip(np.searchsorted(self.mesh, t, side="right") - 1, 0, self.mesh.size - 2)
        h = self.mesh[k + 1] - self.mesh[k]
        return k, (t - self.mesh[k]) / h, h

    def __call__(self, t):
        """y(t), shape (n, m) for t of shape (m,)."""
        k, sigma, _ = self._locate(np.atleast_1d(t))
        lv = self.basis.values(sigma)  # (m, s+1)
        return np.einsum("mr,mrn->nm", lv, self.values[k])

    def sample_times(self):
        """Nodes and collocation points in increasing order, shape (K (s+1) + 1,)."""
        h = np.diff(self.mesh)
        inner = self.mesh[:-1, None] + h[:, None] * self.basis.nodes[None, :]
        return np.concatenate([inner.ravel(), self.mesh[-1:]])

    def uniform_times(self, per_interval: int):
        """``per_interval`` equally spaced times in every interval plus T, shape (K m + 1,)."""
        h = np.diff(self.mesh)
        inner = self.mesh[:-1, None] + h[:, None] * (np.arange(per_interval) / per_interval)
        return np.concatenate([inner.ravel(), self.mesh[-1:]])


class GaussCollocation:
    """Gauss-Legendre collocation of one BVP family (fixed n, n_p, stages, boundary conditions).

    Parameters
    ----------
    rhs : callable
        ``rhs(t, y, p)`` -> F, shape (n, m), for t (m,), y (n, m), p (n_p,).
    jac : callable
        ``jac(t, y, p)`` -> (dF/dy (n, n, m), dF/dp (n, n_p, m) or None).
    bc : tuple of ndarray
        (A (n+n_p, n), B (n+n_p, n), P (n+n_p, n_p), c (n+n_p,)): the linear
        boundary conditions A y(0) + B y(T) + P p = c.
    stages : int
        s, collocation points per interval.
    jac_sparsity : tuple of ndarray, optional
        (rows, cols), each of shape (nnz,): the structural nonzeros of dF/dy.
        If given, ``jac`` returns dF/dy as its nonzeros only, shape (nnz, m)
        (in this order), which saves converting mostly-zero dense blocks.
    linear_rows : dict, optional
        {a: L_a, shape (n,)}: components whose right-hand side is exactly the
        constant linear function F_a(t, y, p) = L_a @ y (e.g. a position whose
        derivative is a velocity). Their stage values are eliminated from every
        Newton block exactly (:mod:`controllers.optimal._elimination`), which
        makes the blocks smaller; the Newton steps are the same up to rounding.
    rhs_expression : tuple of casadi.SX, optional
        (y, F[, t[, p[, c]]]): ``rhs`` and ``jac`` as a CasADi expression F of the state y
        and, if it depends on them, the time t, the parameters p (n_p of them) and
        constants c whose values every solve gives (:meth:`bound`). The residuals and
        Jacobians are then evaluated by compiled per-interval functions
        (:mod:`controllers.optimal._interval_kernels`) instead of ``rhs``, ``jac`` and sparse
        products; same values up to rounding.

    Notes
    -----
    The instance caches sparsity patterns and work buffers per mesh size, so
    one instance must not solve in two threads at once. :meth:`bound` gives a
    solver for another right-hand side or boundary value of the same family
    that shares those caches without changing this instance.
    """

    def __init__(self, rhs, jac, bc, stages: int = 5, jac_sparsity=None, linear_rows=None,
                 rhs_expression=None):
        if int(stages) != stages or not 1 <= stages <= 10:
            raise ValueError(f"stages must be an integer in 1..10, got {stages!r}")
        self.rhs, self.jac = rhs, jac
        A, B = (np.atleast_2d(np.asarray(a, float)) for a in bc[:2])
        P, c = np.asarray(bc[2], float), np.asarray(bc[3], float)
        self.n = n = A.shape[1]
        self.n_p = n_p = P.shape[1] if P.ndim == 2 else 0
        if A.shape != (n + n_p, n) or B.shape != (n + n_p, n) or c.shape != (n + n_p,):
            raise ValueError("boundary conditions must have n + n_p rows")
        self.bc_a, self.bc_b, self.bc_p, self.bc_c = A, B, P.reshape(n + n_p, n_p), c
        self.s = int(stages)
        self.basis = _Basis(self.s)
        b = self.basis
        self.C = b.derivatives(b.tau).T  # (s+1, s): C[r, j] = l_r'(tau_j)
        self.E = b.values(np.array([1.0]))[0]  # (s+1,)
        self._quad_sigma, self._quad_w = gauss_points(self.s + 3)
        self._quad_values = b.values(self._quad_sigma)  # (s+3, s+1)
        self._quad_derivatives = b.derivatives(self._quad_sigma)
        eye = np.eye(n)
        self._ckron = np.kron(self.C[1:, :].T, eye)  # (n s, n s): coefficient of Y_kr in row j
        self._c0kron = np.kron(self.C[0, :][:, None], eye)  # (n s, n)
        self._ekron = np.kron(self.E[1:][None, :], eye)  # (n, n s)
        if jac_sparsity is None:
            rows, cols = np.divmod(np.arange(n * n), n)
            self._jac_dense = True
        else:
            rows, cols = (np.asarray(a, int).ravel() for a in jac_sparsity)
            if rows.shape != cols.shape or rows.size and (rows.max() >= n or cols.max() >= n):
                raise ValueError("jac_sparsity must be two equal-length index arrays below n")
            self._jac_dense = False
        self._jac_nnz = rows.size
        ns = n * self.s
        j = np.arange(self.s)[:, None]
        # Flat positions of point j's entry (row, col) in the transposed (n s) x (n s)
        # interval block (C order).
        self._jac_flat_t = ((j * n + cols[None, :]) * ns + (j * n + rows[None, :])).ravel()
        self._elim = None
        if linear_rows:
            elim = StageElimination(n, self.s, n_p, self.C, self.E, rows, cols, linear_rows)
            self._elim = elim if elim.elim.size else None
        self._kernels, self._constants = None, np.zeros(0)
        if rhs_expression is not None:
            y, F, t, p, c = (tuple(rhs_expression) + (None,) * 3)[:5]
            if (p.numel() if p is not None else 0) != n_p:
                raise ValueError(f"rhs_expression needs the {n_p} parameters as p")
            self._kernels = ResidualKernels(
                y, F, self.C, self.E, self._quad_values, self._quad_derivatives, self._quad_w,
                t=t, p=p, c=c, jac_sparsity=None if self._jac_dense else (rows, cols))
        self._patterns = {}

    def bound(self, rhs=None, jac=None, bc_c=None, constants=None) -> "GaussCollocation":
        """This solver with another ``rhs``/``jac`` (same sizes and sparsity) or
        boundary values ``c`` (shape (n + n_p,)); ``self`` is left unchanged.

        ``constants``: the values of ``rhs_expression``'s constants c for the new ``rhs``
        (which the expression then is); without them a new ``rhs`` is evaluated as given.

        The copy shares the cached sparsity patterns (which depend only on n,
        n_p, s, the boundary matrices and the mesh size), so e.g. one
        inversion problem serves every t_f and the TPBVP every end state
        without rebuilding them.
        """
        other = copy.copy(self)
        if rhs is not None:
            other.rhs = rhs
            if constants is None:
                other._kernels = None  # they evaluate the original right-hand side
        if constants is not None:
            other._constants = np.atleast_1d(np.asarray(constants, float))
        if jac is not None:
            other.jac = jac
        if bc_c is not None:
            c = np.asarray(bc_c, float)
            if c.shape != self.bc_c.shape:
                raise ValueError(f"bc_c must have shape {self.bc_c.shape}, got {c.shape}")
            other.bc_c = c
        return other

    # --- structure --------------------------------------------------------------------
    def _pattern(self, K: int):
        """Index maps and the constant part of the Jacobian for K intervals (cached)."""
        if K in self._patterns:
            return self._patterns[K]
        n, n_p, s = self.n, self.n_p, self.s
        blk = n * (s + 1)
        n_unknowns = K * blk + n + n_p
        nb = n + n_p
        p_cols = K * blk + n + np.arange(n_p)
        rows, cols, vals = [], [], []
        # Boundary conditions: rows 0..nb-1.
        y0_cols, yT_cols = np.arange(n), K * blk + np.arange(n)
        for mat, cc in ((self.bc_a, y0_cols), (self.bc_b, yT_cols), (self.bc_p, p_cols)):
            r, q = np.nonzero(mat)
            rows.append(r)
            cols.append(cc[q])
            vals.append(mat[r, q])
        k = np.arange(K)
        comp = np.arange(n)
        # Collocation rows of (k, j): nb + k blk + (j-1) n + comp; V_kr column: k blk + r n + comp.
        for j in range(s):
            for r in range(s + 1):
                if self.C[r, j] == 0.0:
                    continue
                rr = (nb + k[:, None] * blk + j * n + comp[None, :]).ravel()
                cc = (k[:, None] * blk + r * n + comp[None, :]).ravel()
                rows.append(rr)
                cols.append(cc)
                vals.append(np.full(rr.size, self.C[r, j]))
        # Continuity rows: nb + k blk + s n + comp.
        cont_rows = (nb + k[:, None] * blk + s * n + comp[None, :]).ravel()
        rows.append(cont_rows)
        cols.append(((k[:, None] + 1) * blk + comp[None, :]).ravel())
        vals.append(np.ones(cont_rows.size))
        for r in range(s + 1):
            rows.append(cont_rows)
            cols.append((k[:, None] * blk + r * n + comp[None, :]).ravel())
            vals.append(np.full(cont_rows.size, -self.E[r]))
        lin_rows, lin_cols, lin_vals = (np.concatenate(a) for a in (rows, cols, vals))
        linear = csc_matrix((lin_vals, (lin_rows, lin_cols)), shape=(n_unknowns, n_unknowns))
        # Condensed Newton system in (dY_0..dY_K, dp): boundary rows, then per interval
        # dY_{k+1} - G_k dY_k - H_k dp = r_k, on a fixed CSC pattern.
        n_red = n * (K + 1) + n_p
        rows, cols, vals = [], [], []
        red_p = n * (K + 1) + np.arange(n_p)
        for mat, cc in ((self.bc_a, np.arange(n)), (self.bc_b, K * n + np.arange(n)),
                        (self.bc_p, red_p)):
            r, q = np.nonzero(mat)
            rows.append(r)
            cols.append(cc[q])
            vals.append(mat[r, q])
        crow = nb + k[:, None] * n + comp[None, :]  # (K, n)
        rows.append(crow.ravel())
        cols.append(((k[:, None] + 1) * n + comp[None, :]).ravel())
        vals.append(np.ones(K * n))
        n_static = sum(a.size for a in rows)
        g_rows = np.broadcast_to(crow[:, :, None], (K, n, n)).ravel()
        g_cols = np.broadcast_to((k[:, None, None] * n + comp[None, None, :]), (K, n, n)).ravel()
        h_rows = np.broadcast_to(crow[:, :, None], (K, n, n_p)).ravel()
        h_cols = np.broadcast_to(red_p[None, None, :], (K, n, n_p)).ravel()
        all_rows = np.concatenate(rows + [g_rows, h_rows])
        all_cols = np.concatenate(cols + [g_cols, h_cols])
        keys = all_cols.astype(np.int64) * n_red + all_rows
        unique, inverse = np.unique(keys, return_inverse=True)
        if unique.size != keys.size:
            raise ValueError("boundary conditions overlap the continuity pattern")
        base = np.zeros(unique.size)
        base[inverse[:n_static]] = np.concatenate(vals)
        pat = dict(n_unknowns=n_unknowns, linear=linear, nb=nb, blk=blk, n_red=n_red,
                   indices=(unique % n_red).astype(np.int32),
                   indptr=np.searchsorted(unique // n_red, np.arange(n_red + 1)).astype(np.int32),
                   base=base, pos_g=inverse[n_static:n_static + g_rows.size],
                   pos_h=inverse[n_static + g_rows.size:])
        pat["band"] = band_layout(self.bc_a, self.bc_b, n_p, unique % n_red, unique // n_red)
        if len(self._patterns) > 16:
            self._patterns.clear()
        self._patterns[K] = pat
        return pat

    def _points(self, mesh):
        h = np.diff(mesh)
        return (mesh[:-1, None] + h[:, None] * self.basis.tau[None, :]).ravel(), h

    def _split(self, w, K):
        n, s = self.n, self.s
        blk = n * (s + 1)
        V = w[:K * blk].reshape(K, s + 1, n)
        end = w[K * blk:K * blk + n]
        p = w[K * blk + n:]
        return V, end, p

    def _extras(self, p):
        """The kernels' parameter and constant inputs (the same for every interval)."""
        values = {"p": p, "c": self._constants}
        return [np.ascontiguousarray(values[k]) for k in self._kernels.extras]

    def _collocation_rows(self, R, K):
        """The collocation residuals within R as a view, shape (K, s, n)."""
        n, s = self.n, self.s
        return R[self.n + self.n_p:].reshape(K, n * (s + 1))[:, :n * s].reshape(K, s, n)

    def _residual(self, w, mesh, pat, t_pts, h, hh=None):
        """R(w), F at the collocation points as (K, s, n), the points' y and p.

        The points' y is (n, K s), or with the kernels a view (K, s, n) of ``w``.
        """
        K, n, s = mesh.size - 1, self.n, self.s
        V, end, p = self._split(w, K)
        if self._kernels is not None:
            y_pts = V[:, 1:, :]
            blk, nb = n * (s + 1), pat["nb"]
            V2 = w[:K * blk].reshape(K, blk)
            Y_next = np.empty((K, n))
            Y_next[:-1] = V2[1:, :n]
            Y_next[-1] = end
            R = np.empty(pat["n_unknowns"])
            F = np.empty((K, n * s))
            self._kernels.residual(K, [V2, Y_next, h, mesh[:-1]] + self._extras(p),
                                   [R[nb:].reshape(K, blk), F])
            R[:nb] = self.bc_a @ w[:n] + self.bc_b @ end - self.bc_c
            return R, F.reshape(K, s, n), y_pts, p
        y_pts = V[:, 1:, :].reshape(K * s, n).T
        F = np.ascontiguousarray(np.asarray(self.rhs(t_pts, y_pts, p)).T).reshape(K, s, n)
        R = pat["linear"] @ w
        R[:pat["nb"]] -= self.bc_c
        hh = np.repeat(h, s) if hh is None else hh
        self._collocation_rows(R, K)[...] -= F * hh.reshape(K, s, 1)
        return R, F, y_pts, p

    def _linearize(self, pat, t_pts, y_pts, p, h, mesh=None, previous=None):
        """Factorise the Newton system at the current iterate; returns step(R) -> dw.

        The collocation unknowns of every interval are eliminated with its dense
        (n s) x (n s) block (one LAPACK LU per block, kept for every later
        step with this Jacobian; smaller with eliminated components), leaving the
        sparse condensed system in the node values and parameters (band LU or
        SuperLU).

        ``previous`` (the ``step.blocks`` of a linearisation on an earlier mesh,
        with ``mesh`` given) supplies the factorised blocks of the intervals both
        meshes share; only the other intervals are evaluated and factorised (a
        chord approximation where the iterate has moved since).
        """
        n, n_p, s = self.n, self.n_p, self.s
        K = h.size
        ns = n * s
        red = self._elim
        bs = ns if red is None else red.size  # the factorised block size
        new = np.arange(K)
        old_index = None
        if previous is not None and mesh is not None:
            old_mesh = previous["mesh"]
            j = np.clip(np.searchsorted(old_mesh, mesh[:-1]), 0, old_mesh.size - 2)
            same = (old_mesh[j] == mesh[:-1]) & (old_mesh[j + 1] == mesh[1:])
            old_index = np.where(same, j, -1)
            new = np.flatnonzero(~same)
        factors = BlockFactors(bs, K)
        if old_index is not None:
            reused = np.flatnonzero(old_index >= 0)
            factors.take(reused, previous["factors"], old_index[reused])
        if new.size:
            Kn = new.size
            pts = (new[:, None] * s + np.arange(s)[None, :]).ravel()
            hn = h[new]
            if self._kernels is not None:  # point by point, straight into the (Kn, s nnz) layout
                vals = np.empty((Kn, s * self._jac_nnz))
                dFp = np.empty((Kn, s, n, n_p))
                y_rows = (y_pts if Kn == K else y_pts[new]).reshape(Kn * s, n)
                self._kernels.jacobian(Kn * s, [np.ascontiguousarray(y_rows), t_pts[pts]]
                                       + self._extras(p), [vals] + ([dFp] if n_p else []))
            else:
                dFy, dFp = self.jac(t_pts[pts], y_pts[:, pts], p)
                if self._jac_dense:
                    vals = np.moveaxis(np.asarray(dFy), 2, 0).reshape(Kn, s * n * n)
                else:
                    vals = np.asarray(dFy).reshape(self._jac_nnz, Kn, s).transpose(1, 2, 0)
                    vals = vals.reshape(Kn, -1)
                if n_p:
                    dFp = np.moveaxis(dFp, 2, 0).reshape(Kn, s, n, n_p)
            # The blocks are assembled transposed (C order), i.e. each Mt[i].T is the
            # Fortran-ordered block itself, which LAPACK factorises in place.
            # Filled in a buffer kept per mesh size: a fresh array this large costs its
            # page faults every time. LAPACK factorises in place, so the factors live
            # in it until the next linearisation on a mesh of this size.
            buf = pat.get("blocks")
            if buf is None:
                buf = pat["blocks"] = np.empty((K, bs * bs))
                pat["pivots"] = np.empty((K, bs), np.int32)
            Mt = buf[:Kn]
            rhs = np.empty((Kn, n + n_p, bs))  # right-hand sides, one per row
            if red is None:
                Mt[:] = self._ckron.T.ravel()[None, :]
                Mt[:, self._jac_flat_t] -= hn[:, None] * vals
                rhs[:, :n, :] = -self._c0kron.T[None]
                if n_p:
                    rhs[:, n:, :] = (hn[:, None, None, None] * dFp).reshape(
                        Kn, ns, n_p).transpose(0, 2, 1)
            else:
                jke_new = np.empty((Kn, s * red.n_ke))
                red.assemble(Kn, [vals, hn] + ([np.ascontiguousarray(dFp).reshape(Kn, -1)]
                                               if n_p else []), [Mt, rhs, jke_new])
            # One LAPACK gesv per block factorises it and solves all n + n_p right-hand
            # sides (LAPACK's separate multi-column getrs goes through threaded BLAS-3,
            # which stalls for milliseconds on a busy machine; gesv on blocks this small
            # does not), all blocks in one call (controllers.optimal._lapack_batch).
            bad = factorize_blocks(factors, new, Mt, pat["pivots"][:Kn], rhs)
            if bad >= 0:
                raise np.linalg.LinAlgError(f"singular collocation block in interval {new[bad]}")
            if red is not None:
                XK, rhs = rhs, np.empty((Kn, n + n_p, ns))
                G_new = np.empty((Kn, n, n))
                H_new = np.empty((Kn, n, n_p))
                red.expand(Kn, [XK, hn], [rhs, G_new] + ([H_new] if n_p else []))
        parts = {"X": rhs} if red is None else {"X": rhs, "G": G_new, "H": H_new,
                                                "jke": jke_new}
        if new.size < K:  # the reused intervals' pieces from the previous mesh
            for key, value in list(parts.items()):
                full = np.empty((K,) + previous[key].shape[1:])
                full[old_index >= 0] = previous[key][old_index[old_index >= 0]]
                if new.size:
                    full[new] = value
                parts[key] = full
        X = parts["X"]
        blocks = dict(parts, mesh=mesh, factors=factors)
        Xt = X.reshape(K, n + n_p, ns).transpose(0, 2, 1)
        X1, X2 = Xt[:, :, :n], Xt[:, :, n:]
        if red is None:
            G = self.E[0] * np.eye(n)[None] + self._ekron @ X1  # (K, n, n)
            H = self._ekron @ X2 if n_p else None
        else:
            G, H, jke = parts["G"], parts["H"], parts["jke"]
        data = pat["base"].copy()
        data[pat["pos_g"]] = -G.ravel()
        if n_p:
            data[pat["pos_h"]] = -H.ravel()
        if pat["band"] is None:
            # One matrix per mesh size, its values replaced (SuperLU copies what it needs).
            red_matrix = pat.get("matrix")
            if red_matrix is None:
                red_matrix = pat["matrix"] = csc_matrix(
                    (data, pat["indices"], pat["indptr"]), shape=(pat["n_red"],) * 2)
            else:
                red_matrix.data[:] = data
            solve_red = splu(red_matrix, permc_spec="COLAMD").solve
        else:
            kl, ku, ldab, band_pos, order = pat["band"]
            band = np.zeros(ldab * pat["n_red"])
            band[band_pos] = data
            band_lu, band_piv, info = dgbtrf(band.reshape(-1, ldab).T, kl, ku, overwrite_ab=1)
            if info > 0:
                raise np.linalg.LinAlgError("singular condensed Newton system")

            def solve_red(r):
                return dgbtrs(band_lu, kl, ku, r[order], band_piv, overwrite_b=1)[0]
        nb, blk = pat["nb"], pat["blk"]

        def step(R):
            Rb = R[:nb]
            Rk = R[nb:].reshape(K, blk)
            if red is None:
                X0 = np.ascontiguousarray(Rk[:, :ns])
                factors.solve(X0)
                X0 = -X0
                r_red = np.concatenate([-Rb, (-Rk[:, ns:] + X0 @ self._ekron.T).ravel()])
            else:
                b, CR = np.empty((K, red.size)), np.empty((K, s * red.elim.size))
                red.reduce(K, [Rk, jke, h], [b, CR])
                factors.solve(b)
                X0, rr = np.empty((K, ns)), np.empty((K, n))
                red.expand_step(K, [b, CR, h, Rk], [X0, rr])
                r_red = np.concatenate([-Rb, rr.ravel()])
            d = solve_red(r_red)
            dY = d[:n * (K + 1)].reshape(K + 1, n)
            dp = d[n * (K + 1):]
            if red is None:
                dYc = X0 + np.einsum("kab,kb->ka", X1, dY[:-1])
            else:  # one matrix product per interval, on X as it is stored (K, n + n_p, n s)
                dYc = X0 + np.matmul(dY[:-1, None, :], X[:, :n])[:, 0]
            if n_p:
                dYc += X2 @ dp
            dw = np.empty(pat["n_unknowns"])
            V = dw[:K * blk].reshape(K, s + 1, n)
            V[:, 0] = dY[:-1]
            V[:, 1:] = dYc.reshape(K, s, n)
            dw[K * blk:K * blk + n] = dY[-1]
            dw[K * blk + n:] = dp
            return dw

        step.blocks = blocks
        step.reused = K - new.size
        return step

    # --- solving ----------------------------------------------------------------------
    def _newton(self, w, mesh, newton_tol, bc_tol, max_iter, chord=None, reuse=0.3,
                previous=None, start=None, floor=None):
        """Damped Newton on one mesh, reusing the Jacobian while it contracts well.

        After a full step whose simplified (next-step) norm is at most ``reuse``
        times the step's, that simplified step, already computed with the old
        factorisation, is taken as the next step (a chord step); the Jacobian is
        re-evaluated as soon as a chord step fails the monotonicity test.

        ``previous``: the blocks of the last linearisation on the previous mesh;
        the first linearisation here reuses those of the shared intervals, and
        counts as stale (refreshed, not damped, if its step fails the test).

        ``start``: the residual (R, F, y_pts, p) at ``w`` on this mesh, if already known.

        ``floor``: a stalled relative residual below it (boundary residuals within
        ``bc_tol``) is the round-off floor, taken as converged; None never takes it.

        Returns
        -------
        w, converged, steps, jacobians, message, chord, blocks, state
            ``chord`` is the (factorisation, pending step) to continue with on
            the same mesh (pass it back in), or None; ``blocks`` those of the
            last linearisation (for the next mesh), or None; ``state`` the residual
            (R, F, y_pts, p) at the returned ``w`` when converged, else None.
        """
        pat = self._pattern(mesh.size - 1)
        t_pts, h = self._points(mesh)
        nb, s = pat["nb"], self.s
        hh = np.repeat(h, s)
        K, hh3 = h.size, hh.reshape(h.size, s, 1)

        def small(R, F):
            col = self._collocation_rows(R, K) / hh3
            return (np.all(np.abs(col) <= newton_tol * (1.0 + np.abs(F)))
                    and np.all(np.abs(R[:nb]) <= bc_tol))

        R, F, y_pts, p = (self._residual(w, mesh, pat, t_pts, h, hh) if start is None
                          else start)
        if not np.all(np.isfinite(R)):
            return w, False, 0, 0, "non-finite residual at the initial guess", None, None, None
        if small(R, F):
            return (w, True, 0, 0, "converged", chord,
                    None if chord is None else chord[0].blocks, (R, F, y_pts, p))
        solve_step, pending = chord if chord is not None else (None, None)
        jacobians, lowest, flat = 0, math.inf, 0
        for it in range(1, max_iter + 1):
            fresh = pending is None
            if fresh:
                try:
                    solve_step = self._linearize(pat, t_pts, y_pts, p, h, mesh, previous)
                except (RuntimeError, np.linalg.LinAlgError) as exc:  # exactly singular
                    return (w, False, it, jacobians, f"singular Jacobian ({exc})", None, None,
                            None)
                jacobians += 1
                step = solve_step(R)
                fresh, previous = solve_step.reused == 0, None
            else:
                step = pending
            pending = None
            norm0 = math.sqrt(step @ step)  # np.linalg.norm's arithmetic, without its checks
            alpha, accepted, finite = 1.0, False, False
            for _ in range(8):
                w_try = w + alpha * step
                R_try, F_try, y_try, p_try = self._residual(w_try, mesh, pat, t_pts, h, hh)
                finite = np.all(np.isfinite(R_try))
                if finite:
                    simplified = solve_step(R_try)
                    norm1 = math.sqrt(simplified @ simplified)
                    if norm1 <= (1.0 - 0.2 * alpha) * norm0 or norm0 < 1e-12:
                        accepted = True
                        break
                if not fresh:
                    break  # a stale Jacobian is refreshed, not damped
                alpha *= 0.5
            if not fresh and not accepted:
                continue
            if not accepted and not finite:
                return w, False, it, jacobians, ("Newton iterate left the domain "
                                                 "(non-finite residual)"), None, None, None
            # As in solve_bvp, the shortest trial step is taken even if the test failed.
            w, R, F, y_pts, p = w_try, R_try, F_try, y_try, p_try
            if accepted and alpha == 1.0 and norm1 <= reuse * norm0:
                pending = simplified
            if small(R, F):
                return (w, True, it, jacobians, "converged",
                        None if pending is None else (solve_step, pending), solve_step.blocks,
                        (R, F, y_pts, p))
            if floor is not None and np.all(np.abs(R[:nb]) <= bc_tol):
                col = self._collocation_rows(R, K) / hh3
                relative = float(np.max(np.abs(col) / (1.0 + np.abs(F))))
                flat = flat + 1 if relative > 0.5 * lowest else 0
                lowest = min(lowest, relative)
                if lowest <= floor and flat >= STALLED_STEPS:
                    return (w, True, it, jacobians,
                            f"converged to the residual's round-off floor ({lowest:.1e})",
                            None, solve_step.blocks, (R, F, y_pts, p))
        return (w, False, max_iter, jacobians, f"Newton did not converge in {max_iter} iterations",
                None, None, None)

    def rms_residuals(self, mesh, V, p):
        """Relative RMS ODE residual of the dense solution on every interval, shape (K,)."""
        K, n = mesh.size - 1, self.n
        h = np.diff(mesh)
        if self._kernels is not None:
            rms = np.empty(K)
            self._kernels.rms(K, [np.ascontiguousarray(V).reshape(K, -1), h, mesh[:-1]]
                              + self._extras(p), [rms])
            return rms
        sig, wq = self._quad_sigma, self._quad_w
        lv, ld = self._quad_values, self._quad_derivatives  # (q, s+1)
        y = np.einsum("qr,krn->nkq", lv, V)
        yd = np.einsum("qr,krn->nkq", ld, V) / h[None, :, None]
        t = (mesh[:-1, None] + h[:, None] * sig[None, :]).ravel()
        F = self.rhs(t, y.reshape(n, -1), p).reshape(n, K, sig.size)
        r = (yd - F) / (1.0 + np.abs(F))
        return np.sqrt(np.sum(r ** 2, axis=0) @ wq)

    def initial_unknowns(self, mesh, guess, p_guess=None):
        """Unknown vector from a callable guess(t) -> y (n, m) on ``mesh``."""
        K, s = mesh.size - 1, self.s
        h = np.diff(mesh)
        t = (mesh[:-1, None] + h[:, None] * self.basis.nodes[None, :]).ravel()
        y = np.asarray(guess(t), float).reshape(self.n, K * (s + 1))
        end = np.asarray(guess(mesh[-1:]), float).reshape(self.n)
        p = np.zeros(self.n_p) if p_guess is None else np.asarray(p_guess, float)
        return np.concatenate([y.T.ravel(), end, p])

    def solve(self, mesh, guess, p_guess=None, *, tol=1e-6, newton_tol=1e-10, bc_tol=1e-10,
              max_iter=30, max_intervals=2000, max_refinements=6, safety=0.5,
              coarse_newton_tol=1e-2):
        """Solve on ``mesh``, splitting intervals until every RMS residual is <= ``tol``.

        Parameters
        ----------
        mesh : ndarray, shape (K+1,)
            Initial mesh (s).
        guess : callable
            guess(t) -> y, shape (n, m), for t (m,).
        p_guess : ndarray, shape (n_p,), optional
        tol : float
            Bound on every interval's relative RMS residual of the dense solution.
        newton_tol, bc_tol : float
            Newton stops when every collocation residual is <= newton_tol (1 + |F|)
            and every boundary residual <= bc_tol.
        max_iter : int
            Newton iterations per mesh.
        max_intervals : int
            Largest mesh allowed.
        max_refinements : int
            Mesh refinements allowed.
        safety : float
            Split so that the predicted residual is ``safety * tol``.
        coarse_newton_tol : float
            Newton on a mesh first stops at ``coarse_newton_tol * tol`` (if that is
            looser than ``newton_tol``): enough to judge the mesh and to start a
            refined one from; only a mesh that passes is solved to ``newton_tol``
            (and judged again).

        Returns
        -------
        CollocationResult
            ``converged`` says whether it succeeded; the caller raises.
        """
        mesh = np.asarray(mesh, float)
        w = self.initial_unknowns(mesh, guess, p_guess)
        total, jacobians, meshes, blocks = 0, 0, [], None
        loose = max(newton_tol, coarse_newton_tol * tol)
        floor = ROUND_OFF_GATE * newton_tol
        for refinement in range(max_refinements + 1):
            K = mesh.size - 1
            meshes.append(K)
            w, ok, its, jacs, message, chord, blocks, state = self._newton(
                w, mesh, loose, bc_tol, max_iter, previous=blocks, floor=floor)
            total, jacobians = total + its, jacobians + jacs
            rms = None  # the dense residual, while it is that of the current w
            if ok and loose > newton_tol:
                V, _, p = self._split(w, K)
                rms = self.rms_residuals(mesh, V, p)
                if np.all(rms <= tol):
                    w, ok, its, jacs, message, _, _, _ = self._newton(
                        w, mesh, newton_tol, bc_tol, max_iter, chord=chord, start=state,
                        floor=floor)
                    total, jacobians = total + its, jacobians + jacs
                    if its:
                        rms = None
            V, end, p = self._split(w, K)
            result = CollocationResult(mesh=mesh, values=V.copy(), end=end.copy(), p=p.copy(),
                                       rms_residuals=np.full(K, np.nan), converged=False,
                                       message=message, newton_iterations=total,
                                       jacobian_evaluations=jacobians, meshes=meshes,
                                       basis=self.basis)
            if not ok:
                return result
            if rms is None:
                rms = self.rms_residuals(mesh, V, p)
            result.rms_residuals = rms
            if not np.all(np.isfinite(rms)):
                result.message = "non-finite residual of the dense solution"
                return result
            if np.all(rms <= tol):
                result.converged = True
                result.message = f"converged ({len(meshes)} mesh(es))"
                return result
            if refinement == max_refinements:
                result.message = f"residual above tol after {max_refinements} mesh refinements"
                return result
            # Residual ~ h^s: split interval k into ceil((rms_k / (safety tol))^(1/s)) parts.
            parts = np.where(rms > tol,
                             np.ceil((rms / (safety * tol)) ** (1.0 / self.s)), 1).astype(int)
            if parts.sum() > max_intervals:
                result.message = (f"mesh refinement needs {parts.sum()} intervals, "
                                  f"more than max_intervals={max_intervals}")
                return result
            # Interval k split as np.linspace(mesh[k], mesh[k + 1], parts[k] + 1) does it.
            within = (np.arange(parts.sum()) - np.repeat(np.cumsum(parts) - parts, parts))
            new_mesh = np.concatenate([within * np.repeat(np.diff(mesh) / parts, parts)
                                       + np.repeat(mesh[:-1], parts), mesh[-1:]])
            w = self.initial_unknowns(new_mesh, result, p)
            mesh = new_mesh
        return result  # pragma: no cover (loop always returns)
