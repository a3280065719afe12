"""Equations of motion of the cart with an N-link pendulum (the paper's Sections 2-3).

    D(q) q'' + b(q, q') + h(q) = tau,   tau = [u, 0, ..., 0]

with q = [x, th_1, ..., th_N], absolute angles from the downward vertical, and
the state x = [q, q'] of length 2 (N + 1). The paper's Eq. (18) is the case N = 2.

The closed forms below come from the Lagrangian of the chain. With
beta_i = m_i a_i + l_i * sum_{k>i} m_k (first moment of the links from i outward
about joint i) and gamma_ij = l_min(i,j) * beta_max(i,j):

    D_00 = M + sum m_i,   D_0i = beta_i cos th_i,
    D_ii = I_i + m_i a_i^2 + l_i^2 sum_{k>i} m_k,  D_ij = gamma_ij cos(th_i - th_j),
    b_0  = -sum beta_i th_i'^2 sin th_i + c_cart x',
    b_i  = sum_{j != i} gamma_ij sin(th_i - th_j) th_j'^2 + c_i w_i - c_{i+1} w_{i+1},
    h_i  = beta_i g sin th_i,

where w_i = th_i' - th_{i-1}' is the relative rate of joint i (w_1 = th_1').

Everything is built once as CasADi expressions, so the derivatives the costate
equations, the LQR and the solvers need are exact (algorithmic differentiation),
and numeric evaluation is vectorised over columns.
"""

from __future__ import annotations

from functools import cached_property

import casadi as ca
import numpy as np

from .params import PendulumParams

__all__ = ["ChainDynamics", "symbolic_terms"]


def _moments(p: PendulumParams):
    n = p.n_links
    l = list(p.joint_distances) + [0.0]
    outer_mass = [sum(p.link_masses[i + 1:]) for i in range(n)]
    beta = [p.link_masses[i] * p.com_distances[i] + l[i] * outer_mass[i] for i in range(n)]
    d_diag = [p.inertias[i] + p.link_masses[i] * p.com_distances[i] ** 2 + l[i] ** 2 * outer_mass[i]
              for i in range(n)]
    gamma = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            if i != j:
                lo, hi = min(i, j), max(i, j)
                gamma[i, j] = l[lo] * beta[hi]
    return beta, d_diag, gamma


def symbolic_terms(p: PendulumParams, q, qd):
    """D(q), b(q, q') and h(q) as CasADi expressions.

    Parameters
    ----------
    p : PendulumParams
    q, qd : casadi.SX or casadi.MX, shape (N+1, 1)
        Generalised coordinates [x, th_1..th_N] (m, rad) and their rates.

    Returns
    -------
    D : shape (N+1, N+1)
        Mass matrix (kg, kg m, kg m^2).
    b : shape (N+1,)
        Coriolis, centripetal and viscous damping forces (N, N m).
    h : shape (N+1,)
        Gravity forces (N, N m).
    """
    n = p.n_links
    beta, d_diag, gamma = _moments(p)
    th = [q[i + 1] for i in range(n)]
    thd = [qd[i + 1] for i in range(n)]

    D = ca.SX.zeros(n + 1, n + 1) if isinstance(q, ca.SX) else ca.MX.zeros(n + 1, n + 1)
    D[0, 0] = p.cart_mass + sum(p.link_masses)
    for i in range(n):
        D[0, i + 1] = D[i + 1, 0] = beta[i] * ca.cos(th[i])
        D[i + 1, i + 1] = d_diag[i]
        for j in range(i + 1, n):
            D[i + 1, j + 1] = D[j + 1, i + 1] = gamma[i, j] * ca.cos(th[i] - th[j])

    rel_rate = [thd[0]] + [thd[i] - thd[i - 1] for i in range(1, n)]
    c = list(p.joint_damping)
    b = [-sum(beta[i] * thd[i] ** 2 * ca.sin(th[i]) for i in range(n)) + p.cart_damping * qd[0]]
    h = [0]
    for i in range(n):
        bi = sum(gamma[i, j] * ca.sin(th[i] - th[j]) * thd[j] ** 2 for j in range(n) if j != i)
        bi = bi + c[i] * rel_rate[i]
        if i + 1 < n:
            bi = bi - c[i + 1] * rel_rate[i + 1]
        b.append(bi)
        h.append(beta[i] * p.gravity * ca.sin(th[i]))
    return D, ca.vertcat(*b), ca.vertcat(*h)


class ChainDynamics:
    """Numeric and symbolic equations of motion with exact derivatives.

    Parameters
    ----------
    params : PendulumParams
        The model. Controllers keep the nominal one even when the simulator's
        parameters are perturbed.

    Notes
    -----
    Numeric methods take NumPy arrays and return NumPy arrays. Those marked
    *vectorised* also accept a batch: states of shape (2(N+1), m) with controls
    of shape (m,), and return the batch stacked along the last axis.
    """

    def __init__(self, params: PendulumParams | None = None):
        self.params = params if params is not None else PendulumParams()
        p = self.params
        self.n_dof = p.n_dof
        self.n_state = p.n_state
        nq = self.n_dof

        x = ca.SX.sym("x", 2 * nq)
        u = ca.SX.sym("u")
        q, qd = x[:nq], x[nq:]
        D, b, h = symbolic_terms(p, q, qd)
        tau = ca.vertcat(u, ca.SX.zeros(nq - 1))
        qdd = ca.solve(D, tau - b - h)
        xdot = ca.vertcat(qd, qdd)

        self._x_sym, self._u_sym, self._xdot_sym = x, u, xdot
        self._terms = ca.Function("terms", [x], [D, b, h])
        self._f = ca.Function("f", [x, u], [xdot])
        self._jac = ca.Function("linearisation", [x, u], [ca.jacobian(xdot, x), ca.jacobian(xdot, u)])
        self._energy = ca.Function("energy", [x], [self._energy_expr(q, qd, D)])

    # --- symbolic access for solvers -------------------------------------------------
    def symbolic(self, x, u):
        """x' = f(x, u) as a CasADi expression in the caller's symbols.

        Parameters
        ----------
        x : casadi.SX or casadi.MX, shape (2(N+1), 1)
        u : casadi.SX or casadi.MX, scalar
        """
        return self._f(x, u)

    @property
    def casadi_function(self) -> ca.Function:
        """The CasADi function ``f(x, u) -> x'``."""
        return self._f

    # --- numeric ----------------------------------------------------------------------
    def terms(self, x):
        """D(q) (N+1, N+1), b(q, q') (N+1,), h(q) (N+1,) at one state of shape (2(N+1),)."""
        D, b, h = self._terms(np.asarray(x, float))
        return np.asarray(D), np.asarray(b).ravel(), np.asarray(h).ravel()

    def f(self, x, u):
        """State derivative x' (vectorised), shape (2(N+1),) or (2(N+1), m)."""
        x = np.asarray(x, float)
        out = np.asarray(self._f(x, np.atleast_1d(np.asarray(u, float))[None, :]
                                 if x.ndim == 2 else float(u)))
        return out if x.ndim == 2 else out.ravel()

    def jacobians(self, x, u):
        """A = df/dx of shape (2(N+1), 2(N+1)) and B = df/du of shape (2(N+1),) at one point."""
        A, B = self._jac(np.asarray(x, float), float(u))
        return np.asarray(A), np.asarray(B).ravel()

    def linearisations(self, x, u):
        """A and B at many points at once.

        Parameters
        ----------
        x : ndarray, shape (m, 2(N+1))
        u : ndarray, shape (m,)

        Returns
        -------
        A : ndarray, shape (m, 2(N+1), 2(N+1))
        B : ndarray, shape (m, 2(N+1))
        """
        x = np.atleast_2d(np.asarray(x, float))
        u = np.asarray(u, float).reshape(-1)
        m, n = x.shape
        A, B = self._jac(x.T, u[None, :])
        A = np.asarray(A).reshape(n, m, n).transpose(1, 0, 2)
        return A, np.asarray(B).T.copy()

    def accelerations(self, x, u):
        """q'' of shape (N+1,) at one state under cart force u (N)."""
        return self.f(x, u)[self.n_dof:]

    def energy(self, x):
        """Kinetic plus potential energy (J) at one state; zero potential at the joints' height."""
        return float(self._energy(np.asarray(x, float)))

    def _energy_expr(self, q, qd, D):
        p = self.params
        kinetic = 0.5 * ca.dot(qd, ca.mtimes(D, qd))
        potential = 0
        height = 0
        for i in range(p.n_links):
            th = q[i + 1]
            potential += -p.link_masses[i] * p.gravity * (height + p.com_distances[i] * ca.cos(th))
            if i < p.n_links - 1:
                height = height + p.joint_distances[i] * ca.cos(th)
        return kinetic + potential

    # --- kinematics -------------------------------------------------------------------
    def joint_positions(self, x):
        """Horizontal and vertical positions (m) of the cart joint, each joint and the tip.

        Returns
        -------
        ndarray, shape (N+2, 2)
            Row 0 is joint 1 on the cart, row N+1 the tip of the last drawn link.
        """
        p = self.params
        x = np.asarray(x, float)
        pts = np.zeros((p.n_links + 2, 2))
        pts[0] = (x[0], 0.0)
        reach = list(p.joint_distances) + [p.link_lengths[-1]]
        for i in range(p.n_links):
            th = x[i + 1]
            pts[i + 1] = pts[i] + reach[i] * np.array([np.sin(th), -np.cos(th)])
        return pts

    @cached_property
    def upright_state(self) -> np.ndarray:
        """All links upright (th_i = pi), cart at the origin, at rest; shape (2(N+1),)."""
        x = np.zeros(self.n_state)
        x[1:self.n_dof] = np.pi
        return x

    @cached_property
    def hanging_state(self) -> np.ndarray:
        """All links hanging down at rest; shape (2(N+1),)."""
        return np.zeros(self.n_state)
