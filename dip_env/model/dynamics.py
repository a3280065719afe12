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

import dataclasses
from functools import cached_property

import casadi as ca
import numpy as np

from .params import PendulumParams

__all__ = ["ChainDynamics", "symbolic_terms", "lumped_terms", "accelerations_from_terms", "lumped_parameters",
           "lumped_parameter_names", "params_from_lumped"]


def lumped_parameter_names(n_links: int) -> list[str]:
    """Names of the lumped parameters of an N-link chain, in the order of :func:`lumped_parameters`.

    ``D00`` total mass; ``beta<i>`` first moments; ``J<i>`` link inertias about
    their joints (with the outer links' masses at the next joint); ``gamma<i><j>``
    couplings l_i beta_j (i < j); ``c<i>`` joint damping; ``c_cart`` cart damping.
    """
    n = int(n_links)
    names = ["D00"] + [f"beta{i + 1}" for i in range(n)] + [f"J{i + 1}" for i in range(n)]
    names += [f"gamma{i + 1}{j + 1}" for i in range(n) for j in range(i + 1, n)]
    names += [f"c{i + 1}" for i in range(n)] + ["c_cart"]
    return names


def lumped_parameters(p: PendulumParams) -> np.ndarray:
    """The combinations of physical parameters the equations of motion depend on.

    The equations are linear in these (which is what makes least-squares
    identification possible); many physical parameter sets share one lumped set.

    Returns
    -------
    ndarray, shape (3N + N(N-1)/2 + 2,)
        In the order of :func:`lumped_parameter_names` (kg, kg m, kg m^2, N m s/rad, N s/m).
    """
    n = p.n_links
    l = list(p.joint_distances) + [0.0]
    outer_mass = [sum(p.link_masses[i + 1:]) for i in range(n)]
    beta = [p.link_masses[i] * p.com_distances[i] + l[i] * outer_mass[i] for i in range(n)]
    inertia = [p.inertias[i] + p.link_masses[i] * p.com_distances[i] ** 2 + l[i] ** 2 * outer_mass[i]
               for i in range(n)]
    gamma = [l[i] * beta[j] for i in range(n) for j in range(i + 1, n)]
    return np.array([p.cart_mass + sum(p.link_masses), *beta, *inertia, *gamma,
                     *p.joint_damping, p.cart_damping], float)


def params_from_lumped(theta, template: PendulumParams) -> PendulumParams:
    """A physical parameter set with the given lumped parameters.

    The lumped set fixes the joint distances but not how mass and inertia split
    along each link; the centres of mass a_i (and the drawn lengths, gravity,
    limits) are kept from ``template``.
    Negative dampings (an estimate within its noise of zero) become zero.

    Parameters
    ----------
    theta : array_like, shape (3N + N(N-1)/2 + 2,)
        As :func:`lumped_parameters`.
    template : PendulumParams
        Supplies N, a_i and everything the lumped set does not contain.

    Raises
    ------
    ValueError
        If no physical set with the template's a_i matches (a mass or an
        inertia would be negative, or a joint distance not positive).
    """
    n = template.n_links
    names = lumped_parameter_names(n)
    theta = np.asarray(theta, float).reshape(-1)
    if theta.shape != (len(names),) or not np.all(np.isfinite(theta)):
        raise ValueError(f"theta must hold {len(names)} finite lumped parameters "
                         f"({', '.join(names)}), got {theta!r}")
    val = dict(zip(names, theta))
    a = template.com_distances
    l = [val[f"gamma{i + 1}{n}"] / val[f"beta{n}"] for i in range(n - 1)] + [0.0]
    masses = [0.0] * n
    inertias = [0.0] * n
    for i in reversed(range(n)):
        outer = sum(masses[i + 1:])
        masses[i] = (val[f"beta{i + 1}"] - l[i] * outer) / a[i]
        inertias[i] = val[f"J{i + 1}"] - masses[i] * a[i] ** 2 - l[i] ** 2 * outer
    cart = val["D00"] - sum(masses)
    bad = [f"m{i + 1} = {m:.4g}" for i, m in enumerate(masses) if not m > 0]
    bad += [f"I{i + 1} = {v:.4g}" for i, v in enumerate(inertias) if not v > 0]
    bad += [f"l{i + 1} = {v:.4g}" for i, v in enumerate(l[:-1]) if not v > 0]
    bad += [] if cart > 0 else [f"M = {cart:.4g}"]
    if bad:
        raise ValueError("the lumped parameters have no physical realisation with the template's "
                         "centres of mass: " + ", ".join(bad))
    damping = [max(0.0, val[f"c{i + 1}"]) for i in range(n)]
    return dataclasses.replace(template, cart_mass=cart, link_masses=tuple(masses),
                               joint_distances=tuple(l[:-1]), inertias=tuple(inertias),
                               joint_damping=tuple(damping), cart_damping=max(0.0, val["c_cart"]))


def lumped_terms(theta, q, qd, gravity: float, n_links: int):
    """D(q), b(q, q') and h(q) from lumped parameters, which may be CasADi symbols.

    Parameters
    ----------
    theta : array_like or casadi.SX/MX, shape (3N + N(N-1)/2 + 2,)
        As :func:`lumped_parameters`.
    q, qd : casadi.SX or casadi.MX, shape (N+1, 1)
    gravity : float
        g (m/s^2).
    n_links : int
        N.

    Returns
    -------
    D, b, h
        As :func:`symbolic_terms`.
    """
    n = int(n_links)
    if not isinstance(theta, (ca.SX, ca.MX)):
        theta = [float(v) for v in np.asarray(theta, float).reshape(-1)]
    total = theta[0]
    beta = [theta[1 + i] for i in range(n)]
    inertia = [theta[1 + n + i] for i in range(n)]
    gamma = {}
    k = 1 + 2 * n
    for i in range(n):
        for j in range(i + 1, n):
            gamma[i, j] = gamma[j, i] = theta[k]
            k += 1
    c = [theta[k + i] for i in range(n)]
    c_cart = theta[k + n]
    th = [q[i + 1] for i in range(n)]
    thd = [qd[i + 1] for i in range(n)]

    sym = ca.MX if isinstance(q, ca.MX) or isinstance(theta, ca.MX) else ca.SX
    D = sym.zeros(n + 1, n + 1)
    D[0, 0] = total
    for i in range(n):
        D[0, i + 1] = D[i + 1, 0] = beta[i] * ca.cos(th[i])
        D[i + 1, i + 1] = inertia[i]
        for j in range(i + 1, n):
            D[i + 1, j + 1] = D[j + 1, i + 1] = gamma[i, j] * ca.cos(th[i] - th[j])

    rel_rate = [thd[0]] + [thd[i] - thd[i - 1] for i in range(1, n)]
    b = [-sum(beta[i] * thd[i] ** 2 * ca.sin(th[i]) for i in range(n)) + c_cart * qd[0]]
    h = [0]
    for i in range(n):
        bi = sum(gamma[i, j] * ca.sin(th[i] - th[j]) * thd[j] ** 2 for j in range(n) if j != i)
        bi = bi + c[i] * rel_rate[i]
        if i + 1 < n:
            bi = bi - c[i + 1] * rel_rate[i + 1]
        b.append(bi)
        h.append(beta[i] * gravity * ca.sin(th[i]))
    return D, ca.vertcat(*b), ca.vertcat(*h)


def accelerations_from_terms(D, b, h, u):
    """q'' = D^-1 (tau - b - h) with tau = [u, 0, ..., 0], as a CasADi expression.

    The one place the equations of motion are solved for the accelerations
    (:class:`ChainDynamics` and re-planning's parametric model both use it).

    Parameters
    ----------
    D, b, h : casadi.SX or casadi.MX
        From :func:`symbolic_terms` or :func:`lumped_terms`, shapes (N+1, N+1), (N+1,), (N+1,).
    u : casadi.SX or casadi.MX, scalar
        Cart force (N).

    Returns
    -------
    casadi.SX or casadi.MX, shape (N+1,)
        [x'', th_1'', ..., th_N''] (m/s^2, rad/s^2).
    """
    sym = ca.MX if isinstance(D, ca.MX) else ca.SX
    tau = ca.vertcat(u, sym.zeros(D.shape[0] - 1))
    return ca.solve(D, tau - b - h)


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
    return lumped_terms(lumped_parameters(p), q, qd, p.gravity, p.n_links)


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
        xdot = ca.vertcat(qd, accelerations_from_terms(D, b, h, u))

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
