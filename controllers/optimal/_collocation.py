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
interval), which leaves a sparse system in the node values Y_k and p alone,
assembled into a fixed CSC pattern and factorised by SuperLU.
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
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg.lapack import dgesv, dgetrs
from scipy.sparse import csc_matrix
from scipy.sparse.linalg import splu

__all__ = ["GaussCollocation", "CollocationResult", "gauss_points"]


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

    Notes
    -----
    The instance caches sparsity patterns and work buffers per mesh size, so
    one instance must not solve in two threads at once. :meth:`bound` gives a
    solver for another right-hand side or boundary value of the same family
    that shares those caches without changing this instance.
    """

    def __init__(self, rhs, jac, bc, stages: int = 5, jac_sparsity=None):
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
        self._patterns = {}

    def bound(self, rhs=None, jac=None, bc_c=None) -> "GaussCollocation":
        """This solver with another ``rhs``/``jac`` (same sizes and sparsity) or
        boundary values ``c`` (shape (n + n_p,)); ``self`` is left unchanged.

        The copy shares the cached sparsity patterns (which depend only on n,
        n_p, s, the boundary matrices and the mesh size), so e.g. one
        inversion problem serves every t_f and the TPBVP every end state
        without rebuilding them.
        """
        other = copy.copy(self)
        if rhs is not None:
            other.rhs = rhs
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
                   pos_h=inverse[n_static + g_rows.size:],
                   pt_rows=nb + np.repeat(k * blk, s) + np.tile(np.arange(s) * n, K))
        # Rows of the collocation residuals, (n, K s): component by point.
        pat["pt_idx"] = pat["pt_rows"][None, :] + np.arange(n)[:, None]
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

    def _residual(self, w, mesh, pat, t_pts, h, hh=None):
        K, n, s = mesh.size - 1, self.n, self.s
        V, _, p = self._split(w, K)
        y_pts = V[:, 1:, :].reshape(K * s, n).T
        F = self.rhs(t_pts, y_pts, p)  # (n, K s)
        R = pat["linear"] @ w
        R[:pat["nb"]] -= self.bc_c
        R[pat["pt_idx"]] -= F * (np.repeat(h, s) if hh is None else hh)[None, :]
        return R, F, y_pts, p

    def _linearize(self, pat, t_pts, y_pts, p, h, mesh=None, previous=None):
        """Factorise the Newton system at the current iterate; returns step(R) -> dw.

        The collocation unknowns of every interval are eliminated with its dense
        (n s) x (n s) block (one LAPACK LU per block, kept for every later
        step with this Jacobian), leaving the sparse condensed system in the
        node values and parameters (SuperLU).

        ``previous`` (the ``step.blocks`` of a linearisation on an earlier mesh,
        with ``mesh`` given) supplies the factorised blocks of the intervals both
        meshes share; only the other intervals are evaluated and factorised (a
        chord approximation where the iterate has moved since).
        """
        n, n_p, s = self.n, self.n_p, self.s
        K = h.size
        ns = n * s
        new = np.arange(K)
        old_index = None
        if previous is not None and mesh is not None:
            old_mesh = previous["mesh"]
            j = np.clip(np.searchsorted(old_mesh, mesh[:-1]), 0, old_mesh.size - 2)
            same = (old_mesh[j] == mesh[:-1]) & (old_mesh[j + 1] == mesh[1:])
            old_index = np.where(same, j, -1)
            new = np.flatnonzero(~same)
        factors = [None] * K
        X = np.empty((K, n + n_p, ns))
        if old_index is not None:
            for k in np.flatnonzero(old_index >= 0):
                factors[k] = previous["factors"][old_index[k]]
            X[old_index >= 0] = previous["X"][old_index[old_index >= 0]]
        if new.size:
            Kn = new.size
            pts = (new[:, None] * s + np.arange(s)[None, :]).ravel()
            dFy, dFp = self.jac(t_pts[pts], y_pts[:, pts], p)
            hn = h[new]
            if self._jac_dense:
                vals = np.moveaxis(np.asarray(dFy), 2, 0).reshape(Kn, s * n * n)
            else:
                vals = np.asarray(dFy).reshape(self._jac_nnz, Kn, s).transpose(1, 2, 0)
                vals = vals.reshape(Kn, -1)
            # The blocks are assembled transposed (C order), i.e. each Mt[i].T is the
            # Fortran-ordered block itself, which LAPACK factorises in place.
            # Filled in a buffer kept per mesh size: a fresh array this large costs its
            # page faults every time. LAPACK factorises in place, so the factors live
            # in it until the next linearisation on a mesh of this size.
            buf = pat.get("blocks")
            if buf is None:
                buf = pat["blocks"] = np.empty((K, ns * ns))
            Mt = buf[:Kn]
            Mt[:] = self._ckron.T.ravel()[None, :]
            Mt[:, self._jac_flat_t] -= hn[:, None] * vals
            Mt = Mt.reshape(Kn, ns, ns)
            rhs = np.empty((Kn, n + n_p, ns))  # right-hand sides, one per row
            rhs[:, :n, :] = -self._c0kron.T[None]
            if n_p:
                rhs[:, n:, :] = (hn[:, None, None, None] * np.moveaxis(dFp, 2, 0).reshape(
                    Kn, s, n, n_p)).reshape(Kn, ns, n_p).transpose(0, 2, 1)
            # One LAPACK gesv per block factorises it and solves all n + n_p right-hand
            # sides (LAPACK's separate multi-column getrs goes through threaded BLAS-3,
            # which stalls for milliseconds on a busy machine; gesv on blocks this small
            # does not).
            for i, k in enumerate(new):
                lu, piv, x, info = dgesv(Mt[i].T, rhs[i].T, overwrite_a=1, overwrite_b=1)
                if info > 0:
                    raise np.linalg.LinAlgError(f"singular collocation block in interval {k}")
                factors[k] = (lu, piv)
                X[k] = x.T
        blocks = {"mesh": mesh, "factors": factors, "X": X}
        X = X.transpose(0, 2, 1)
        X1, X2 = X[:, :, :n], X[:, :, n:]
        G = self.E[0] * np.eye(n)[None] + self._ekron @ X1  # (K, n, n)
        data = pat["base"].copy()
        data[pat["pos_g"]] = -G.ravel()
        if n_p:
            data[pat["pos_h"]] = -(self._ekron @ X2).ravel()
        lu_red = splu(csc_matrix((data, pat["indices"], pat["indptr"]),
                                 shape=(pat["n_red"],) * 2), permc_spec="COLAMD")
        nb, blk = pat["nb"], pat["blk"]

        def step(R):
            Rb = R[:nb]
            Rk = R[nb:].reshape(K, blk)
            X0 = np.empty((K, ns))
            for k, (lu, piv) in enumerate(factors):
                X0[k] = dgetrs(lu, piv, Rk[k, :ns])[0]
            X0 = -X0
            r_red = np.concatenate([-Rb, (-Rk[:, ns:] + X0 @ self._ekron.T).ravel()])
            d = lu_red.solve(r_red)
            dY = d[:n * (K + 1)].reshape(K + 1, n)
            dp = d[n * (K + 1):]
            dYc = X0 + np.einsum("kab,kb->ka", X1, dY[:-1])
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
                previous=None):
        """Damped Newton on one mesh, reusing the Jacobian while it contracts well.

        After a full step whose simplified (next-step) norm is at most ``reuse``
        times the step's, that simplified step, already computed with the old
        factorisation, is taken as the next step (a chord step); the Jacobian is
        re-evaluated as soon as a chord step fails the monotonicity test.

        ``previous``: the blocks of the last linearisation on the previous mesh;
        the first linearisation here reuses those of the shared intervals, and
        counts as stale (refreshed, not damped, if its step fails the test).

        Returns
        -------
        w, converged, steps, jacobians, message, chord, blocks
            ``chord`` is the (factorisation, pending step) to continue with on
            the same mesh (pass it back in), or None; ``blocks`` those of the
            last linearisation (for the next mesh), or None.
        """
        pat = self._pattern(mesh.size - 1)
        t_pts, h = self._points(mesh)
        nb, s = pat["nb"], self.s
        hh = np.repeat(h, s)

        def small(R, F):
            col = R[pat["pt_idx"]] / hh[None, :]
            return (np.all(np.abs(col) <= newton_tol * (1.0 + np.abs(F)))
                    and np.all(np.abs(R[:nb]) <= bc_tol))

        R, F, y_pts, p = self._residual(w, mesh, pat, t_pts, h, hh)
        if not np.all(np.isfinite(R)):
            return w, False, 0, 0, "non-finite residual at the initial guess", None, None
        if small(R, F):
            return (w, True, 0, 0, "converged", chord,
                    None if chord is None else chord[0].blocks)
        solve_step, pending = chord if chord is not None else (None, None)
        jacobians = 0
        for it in range(1, max_iter + 1):
            fresh = pending is None
            if fresh:
                try:
                    solve_step = self._linearize(pat, t_pts, y_pts, p, h, mesh, previous)
                except (RuntimeError, np.linalg.LinAlgError) as exc:  # exactly singular
                    return w, False, it, jacobians, f"singular Jacobian ({exc})", None, None
                jacobians += 1
                step = solve_step(R)
                fresh, previous = solve_step.reused == 0, None
            else:
                step = pending
            pending = None
            norm0 = np.linalg.norm(step)
            alpha, accepted, finite = 1.0, False, False
            for _ in range(8):
                w_try = w + alpha * step
                R_try, F_try, y_try, p_try = self._residual(w_try, mesh, pat, t_pts, h, hh)
                finite = np.all(np.isfinite(R_try))
                if finite:
                    simplified = solve_step(R_try)
                    norm1 = np.linalg.norm(simplified)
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
                                                 "(non-finite residual)"), None, None
            # As in solve_bvp, the shortest trial step is taken even if the test failed.
            w, R, F, y_pts, p = w_try, R_try, F_try, y_try, p_try
            if accepted and alpha == 1.0 and norm1 <= reuse * norm0:
                pending = simplified
            if small(R, F):
                return (w, True, it, jacobians, "converged",
                        None if pending is None else (solve_step, pending), solve_step.blocks)
        return (w, False, max_iter, jacobians, f"Newton did not converge in {max_iter} iterations",
                None, None)

    def rms_residuals(self, mesh, V, p):
        """Relative RMS ODE residual of the dense solution on every interval, shape (K,)."""
        K, n = mesh.size - 1, self.n
        h = np.diff(mesh)
        sig, wq = self._quad_sigma, self._quad_w
        lv = self.basis.values(sig)  # (q, s+1)
        ld = self.basis.derivatives(sig)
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
        for refinement in range(max_refinements + 1):
            K = mesh.size - 1
            meshes.append(K)
            w, ok, its, jacs, message, chord, blocks = self._newton(
                w, mesh, loose, bc_tol, max_iter, previous=blocks)
            total, jacobians = total + its, jacobians + jacs
            if ok and loose > newton_tol:
                V, _, p = self._split(w, K)
                rms = self.rms_residuals(mesh, V, p)
                if np.all(rms <= tol):
                    w, ok, its, jacs, message, _, _ = self._newton(
                        w, mesh, newton_tol, bc_tol, max_iter, chord=chord)
                    total, jacobians = total + its, jacobians + jacs
            V, end, p = self._split(w, K)
            result = CollocationResult(mesh=mesh, values=V.copy(), end=end.copy(), p=p.copy(),
                                       rms_residuals=np.full(K, np.nan), converged=False,
                                       message=message, newton_iterations=total,
                                       jacobian_evaluations=jacobians, meshes=meshes,
                                       basis=self.basis)
            if not ok:
                return result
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
            new_mesh = np.concatenate([np.linspace(mesh[k], mesh[k + 1], q + 1)[:-1]
                                       for k, q in enumerate(parts)] + [mesh[-1:]])
            w = self.initial_unknowns(new_mesh, result, p)
            mesh = new_mesh
        return result  # pragma: no cover (loop always returns)
