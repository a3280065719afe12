"""Graichen's inversion-based feedforward swing-up (the paper's Section 4, Eqs. (26)-(27)).

With the cart acceleration as the input, the cart position is prescribed as a
sum of cosines with 2N free parameters,

    x(t) = sum_{i=1}^{2N} p_i phi_i(t),
    phi_i(t) = cos((1+i) w t) - 1          (i odd),
    phi_i(t) = cos((1+i) w t) - cos(w t)   (i even),     w = pi / t_f,

which is the paper's Eq. (27) for N = 2 and meets the four cart boundary
conditions x = x' = 0 at t = 0 and t = t_f for any p. The links then follow the
internal dynamics, rows 1..N of D q'' + b + h = 0 with x'' given (Eq. (26)),

    D_tt(th) th'' = -(b_t + h_t + D_t0 x''(t)),

a 2N-dimensional ODE with 4N boundary conditions (hanging at rest at t = 0,
upright at rest at t = t_f): a BVP with 2N unknown parameters, solved by
Gauss-Legendre collocation (:mod:`controllers.optimal._collocation`, the default) or
scipy's ``solve_bvp``, both with exact CasADi Jacobians. The cart force
realising the motion comes from row 0 of the full dynamics, cart mass included.

Starting guess
--------------
No paper values are used. The links are guessed to rise monotonically,
th_i(t) = pi (1 - cos(w t)) / 2, with p = 0 (cart at rest); for t_f up to about
2.6 s this lands on Graichen's solution (at t_f = 2.2 s the paper's p to four
decimals). That branch's cart travel grows without bound near t_f = 2.7 s;
beyond, the solutions have the outer link swing out first, and a guess with
that shape ("preswing") converges. :func:`solve_inversion` tries both, then
continuation in t_f from anchor times (``settings["start"]`` records which).
"""

from __future__ import annotations

import time
from functools import lru_cache

import casadi as ca
import numpy as np
from scipy.integrate import solve_bvp
from scipy.interpolate import CubicSpline

from dip_env.model import PendulumParams

from controllers.errors import SolverDidNotConverge
from controllers.optimal._bvp import (BatchEvaluator, batch_jacobian, check_tf,
                   constant_jacobian_rows, effort_quadrature, jit_compiled, model_terms)
from controllers.optimal._collocation import GaussCollocation
from controllers.optimal.trajectory import Trajectory
from controllers.optimal.winding import check_winding, paper_winding, winding_of

__all__ = ["InversionProblem", "solve_inversion", "cart_basis", "link_rise", "GUESS_KINDS",
           "SOLVERS"]

#: The BVP solvers: Gauss-Legendre collocation (default) and scipy's solve_bvp.
SOLVERS = ("collocation", "scipy")
#: Gauss points per interval and initial uniform intervals of the collocation solver.
COLLOCATION_STAGES, COLLOCATION_INTERVALS = 7, 8


class _CollocationOutcome:
    """A collocation result with the attributes of scipy's BVP result that are used here."""

    def __init__(self, res, stages):
        self.sol = res
        self.p = res.p
        self.x = res.uniform_times(3 * (stages + 1))
        self.rms_residuals = res.rms_residuals
        self.status = 0 if res.converged else 1
        self.message = res.message

#: The generic starting guesses, in the order they are tried.
GUESS_KINDS = ("monotone", "preswing")


def link_rise(t, tf: float, n_links: int, kind: str = "monotone", winding=None):
    """Smooth, model-independent link angles from hanging to upright, and their derivatives.

    Every link rises as th_i(t) = pi w_i (1 - cos(w t)) / 2, w = pi / tf, to its
    upright in the winding (w_1..w_N) (default all 1); then

    * ``"monotone"``: nothing more;
    * ``"preswing"``: the outermost link adds + sin(2 w t) rad (swings out ahead, then lags),
      the shape the solutions take for longer swing-up times;
    * ``"counterswing"``: the innermost link adds - sin(2 w t) rad (first swings back).

    Parameters
    ----------
    t : ndarray, shape (m,)
        Times (s) in [0, tf].
    tf : float
        Swing-up time (s).
    n_links : int
        N.
    kind : {"monotone", "preswing", "counterswing"}
    winding : sequence of odd int, optional
        End angles th_i(tf) = pi w_i (:mod:`controllers.optimal.winding`).

    Returns
    -------
    th, thd, thdd : ndarray, shape (N, m)
        Angles (rad), rates (rad/s) and accelerations (rad/s^2).
    """
    shifts = {"monotone": None, "preswing": (n_links - 1, 1.0), "counterswing": (0, -1.0)}
    if kind not in shifts:
        raise ValueError(f"kind must be one of {tuple(shifts)}, got {kind!r}")
    ends = np.pi * np.asarray(paper_winding(n_links) if winding is None
                              else check_winding(winding, n_links), float)[:, None]
    w = np.pi / tf
    t = np.asarray(t, float)
    th = 0.5 * ends * (1.0 - np.cos(w * t))[None, :]
    thd = 0.5 * ends * w * np.sin(w * t)[None, :]
    thdd = 0.5 * ends * w ** 2 * np.cos(w * t)[None, :]
    if shifts[kind] is not None:
        i, sign = shifts[kind]
        th[i] += sign * np.sin(2 * w * t)
        thd[i] += sign * 2 * w * np.cos(2 * w * t)
        thdd[i] -= sign * 4 * w ** 2 * np.sin(2 * w * t)
    return th, thd, thdd


def cart_basis(t, tf: float, n_params: int, derivative: int = 0) -> np.ndarray:
    """The cart-trajectory basis phi_i(t) of Eq. (27) and its derivatives.

    Parameters
    ----------
    t : array_like, shape (m,)
        Times (s).
    tf : float
        Swing-up time (s).
    n_params : int
        Number of free parameters (2N).
    derivative : {0, 1, 2}
        Which time derivative.

    Returns
    -------
    ndarray, shape (n_params, m)
        Row i-1 is phi_i (m per unit p_i), or its derivative.
    """
    t = np.atleast_1d(np.asarray(t, float))
    if derivative not in (0, 1, 2):
        raise ValueError(f"derivative must be 0, 1 or 2, got {derivative}")
    w = np.pi / tf
    i = np.arange(1, n_params + 1)
    k = (1 + i)[:, None] * w  # angular frequencies (rad/s), (n_params, 1)
    odd = (i % 2 == 1)[:, None]
    kt, wt = k * t[None, :], w * t[None, :]
    if derivative == 0:
        return np.cos(kt) - np.where(odd, 1.0, np.cos(wt))
    if derivative == 1:
        return -k * np.sin(kt) - np.where(odd, 0.0, -w * np.sin(wt))
    return -k ** 2 * np.cos(kt) - np.where(odd, 0.0, -w ** 2 * np.cos(wt))


def _cart_bases(t, tf: float, n_params: int) -> np.ndarray:
    """:func:`cart_basis` for derivatives 0, 1 and 2 at once (the same values), (3, n, m)."""
    t = np.atleast_1d(np.asarray(t, float))
    w = np.pi / tf
    i = np.arange(1, n_params + 1)
    k = (1 + i)[:, None] * w
    odd = (i % 2 == 1)[:, None]
    kt, wt = k * t[None, :], w * t[None, :]
    cos_kt, sin_kt, cos_wt, sin_wt = np.cos(kt), np.sin(kt), np.cos(wt), np.sin(wt)
    return np.stack([cos_kt - np.where(odd, 1.0, cos_wt),
                     -k * sin_kt - np.where(odd, 0.0, -w * sin_wt),
                     -k ** 2 * cos_kt - np.where(odd, 0.0, -w ** 2 * cos_wt)])


class InversionProblem:
    """The inversion-based BVP for an N-link chain, built once per model.

    Parameters
    ----------
    params : PendulumParams, optional
        The model (default: the paper's DIP).
    """

    def __init__(self, params: PendulumParams | None = None):
        self.params = params if params is not None else PendulumParams()
        n = self.params.n_links
        self.n_links = n
        self.n_params = 2 * n
        # The cart motion enters through (x, x', x''), so one symbolic function of
        # those serves every t_f; the basis is evaluated numerically.
        y = ca.SX.sym("y", 2 * n)
        cart = ca.SX.sym("cart", 3)
        q = ca.vertcat(cart[0], y[:n])
        qd = ca.vertcat(cart[1], y[n:])
        # The model folded in for a shipped pendulum, else its lumped parameters as the
        # functions' last input (model_terms: a new pendulum compiles nothing).
        D, b, h, consts, self._values = model_terms(self.params, q, qd)
        thdd = -ca.solve(D[1:, 1:], b[1:] + h[1:] + D[1:, 0] * cart[2])
        rhs = ca.vertcat(y[n:], thdd)
        qdd = ca.vertcat(cart[2], thdd)
        force = ca.mtimes(D[0, :], qdd) + b[0] + h[0]
        # Compiled once here (see jit_compiled): the collocation solver evaluates them
        # on hundreds of points per Newton step.
        fixed = self._values
        self._rhs = BatchEvaluator(jit_compiled(ca.Function("internal_rhs", [y, cart, *consts],
                                                            [rhs])), fixed)
        self._jac = BatchEvaluator(jit_compiled(ca.Function(
            "internal_jac", [y, cart, *consts], [ca.jacobian(rhs, y), ca.jacobian(rhs, cart)])),
            fixed)
        self._force = BatchEvaluator(jit_compiled(ca.Function("cart_force", [y, cart, *consts],
                                                              [force])), fixed)
        eye, zero = np.eye(2 * n), np.zeros((2 * n, 2 * n))
        start = np.zeros(2 * n)
        end = self.end_values()
        # The same right-hand side as a function of (y, t, p; t_f), the cart motion from
        # the basis of Eq. (27), for the collocation solver's compiled kernels; the rows
        # th' = th_dot are eliminated from its Newton blocks.
        t, tf = ca.SX.sym("t"), ca.SX.sym("tf")
        p = ca.SX.sym("p", self.n_params)
        w = ca.pi / tf
        bases = [[], [], []]
        for i in range(1, self.n_params + 1):
            k = (1 + i) * w
            odd = i % 2 == 1
            bases[0].append(ca.cos(k * t) - (1.0 if odd else ca.cos(w * t)))
            bases[1].append(-k * ca.sin(k * t) - (0.0 if odd else -w * ca.sin(w * t)))
            bases[2].append(-k ** 2 * ca.cos(k * t) - (0.0 if odd else -w ** 2 * ca.cos(w * t)))
        motion = ca.vertcat(*[ca.dot(p, ca.vertcat(*basis)) for basis in bases])
        F = ca.substitute(rhs, cart, motion)
        # One solver (and its cached sparsity patterns) serves every t_f: only the
        # right-hand side depends on it, bound per solve (GaussCollocation.bound).
        self._collocation = GaussCollocation(
            None, None, (np.vstack([eye, zero]), np.vstack([zero, eye]),
                         np.zeros((4 * n, self.n_params)), np.concatenate([start, end])),
            stages=COLLOCATION_STAGES,
            linear_rows=constant_jacobian_rows(F, y, [t, p, tf, *consts]),
            rhs_expression=(y, ca.cse(F), t, p, ca.vertcat(tf, *consts)))

    # --- pieces of the BVP -------------------------------------------------------------
    def end_values(self, winding=None) -> np.ndarray:
        """[th(t_f), th'(t_f)] upright at rest, th_i = pi w_i (default winding all 1), (2N,)."""
        w = paper_winding(self.n_links) if winding is None else check_winding(winding,
                                                                               self.n_links)
        return np.concatenate([np.pi * np.asarray(w, float), np.zeros(self.n_links)])

    def cart_motion(self, t, p, tf):
        """Cart position, velocity and acceleration, shape (3, m), for parameters p (2N,)."""
        p = np.asarray(p, float)
        basis = _cart_bases(t, tf, self.n_params)
        return np.vstack([p @ basis[d] for d in range(3)])

    def _functions(self, tf, winding=None):
        n, k = self.n_links, self.n_params
        # The solvers evaluate these at the same times over and over (every Newton
        # step on a mesh), so the cart basis there is computed once.
        bases = {}

        def basis_at(t):
            key = t.tobytes()
            basis = bases.get(key)
            if basis is None:
                if len(bases) >= 4:
                    bases.clear()
                basis = bases[key] = _cart_bases(t, tf, k)
            return basis  # (3, k, m)

        def motion(t, p):
            basis = basis_at(np.asarray(t, float))
            p = np.asarray(p, float)
            return np.vstack([p @ basis[d] for d in range(3)]), basis

        def fun(t, y, p):
            return np.asarray(self._rhs(y, motion(t, p)[0]))

        def fun_jac(t, y, p):
            cart, basis = motion(t, p)
            jy, jc = self._jac(y, cart)
            J_y = batch_jacobian(jy, n_rows=2 * n, n_cols=2 * n)
            J_c = batch_jacobian(jc, n_rows=2 * n, n_cols=3)
            J_p = np.einsum("icm,ckm->ikm", J_c, basis)
            return J_y, J_p

        start = np.zeros(2 * n)
        end = self.end_values(winding)

        def bc(ya, yb, p):
            return np.concatenate([ya - start, yb - end])

        eye = np.eye(2 * n)
        zero = np.zeros((2 * n, 2 * n))
        dbc_dya = np.vstack([eye, zero])
        dbc_dyb = np.vstack([zero, eye])
        dbc_dp = np.zeros((4 * n, k))

        def bc_jac(ya, yb, p):
            return dbc_dya, dbc_dyb, dbc_dp

        return fun, fun_jac, bc, bc_jac

    def generic_guess(self, tf, kind: str = "monotone", n_nodes: int = 41, winding=None):
        """A model-independent starting guess, with the cart at rest (p = 0).

        Parameters
        ----------
        tf : float
            Swing-up time (s).
        kind : {"monotone", "preswing"}
            The shape of :func:`link_rise`.
        n_nodes : int
            Uniform mesh size.
        winding : sequence of odd int, optional
            The links' end angles pi w_i (default all 1).

        Returns
        -------
        t : (n_nodes,), y : (2N, n_nodes), p : (2N,)
        """
        if kind not in GUESS_KINDS:
            raise ValueError(f"kind must be one of {GUESS_KINDS}, got {kind!r}")
        t = np.linspace(0.0, tf, n_nodes)
        th, thd, _ = link_rise(t, tf, self.n_links, kind, winding)
        return t, np.vstack([th, thd]), np.zeros(self.n_params)

    def solve_collocation(self, tf, t_guess, y_guess, p_guess, *, tol=1e-8, max_nodes=5000,
                          winding=None):
        """Gauss-Legendre collocation from a sampled guess; a solve_bvp-like result object."""
        fun, fun_jac, _, _ = self._functions(tf)
        col = self._collocation.bound(fun, fun_jac, bc_c=np.concatenate(
            [np.zeros(2 * self.n_links), self.end_values(winding)]),
            constants=np.concatenate([[tf], *self._values]))
        spline = CubicSpline(np.asarray(t_guess, float), np.asarray(y_guess, float), axis=1)
        max_intervals = max(1, (max_nodes - 1) // (COLLOCATION_STAGES + 1))
        k0 = min(COLLOCATION_INTERVALS, max_intervals)
        res = col.solve(np.linspace(0.0, tf, k0 + 1), spline, p_guess, tol=tol,
                        max_intervals=max_intervals)
        return _CollocationOutcome(res, COLLOCATION_STAGES)

    def solve_bvp(self, tf, t_guess, y_guess, p_guess, *, tol=1e-8, max_nodes=5000,
                  winding=None):
        """One solve_bvp run; returns scipy's result object (check ``.status``)."""
        fun, fun_jac, bc, bc_jac = self._functions(tf, winding)
        return solve_bvp(fun, bc, t_guess, y_guess, p=np.asarray(p_guess, float), tol=tol,
                         max_nodes=max_nodes, fun_jac=fun_jac, bc_jac=bc_jac, bc_tol=1e-10)

    # --- result ------------------------------------------------------------------------
    def to_trajectory(self, tf, res, settings, winding=None) -> Trajectory:
        """Full-state trajectory, cart force and effort of a converged BVP result."""
        n, p = self.n_links, res.p

        def links_cart_force(t):
            y = res.sol(t)
            cart = self.cart_motion(t, p, tf)
            return y, cart, np.asarray(self._force(y, cart)).ravel()

        t = res.x
        y, cart, u = links_cart_force(t)
        x = np.vstack([cart[0], y[:n], cart[1], y[n:]])
        x_dot = np.vstack([x[n + 1:], cart[2], np.asarray(self._rhs(y, cart))[n:]])
        # Gauss quadrature on the solver's mesh: inside a mesh interval the solution
        # is smooth (a collocation polynomial, or solve_bvp's cubic on its nodes).
        mesh = res.sol.mesh if hasattr(res.sol, "mesh") else t
        cost = effort_quadrature(mesh, lambda tq: links_cart_force(tq)[2])
        return Trajectory(t=t, x=x.T, u=u, x_dot=x_dot.T, params=self.params, tf=tf, cost=cost,
                          max_residual=float(np.max(res.rms_residuals)), method="inversion",
                          settings=settings,
                          extra={"p_inversion": [float(v) for v in p],
                                 "winding": [int(v) for v in np.rint(
                                     self.end_values(winding)[:n] / np.pi)]})


@lru_cache(maxsize=8)
def _problem(params: PendulumParams) -> InversionProblem:
    return InversionProblem(params)


def _resampled(res, n_links, tf_from, tf_to, n_nodes=61):
    """A converged solution stretched in time to ``tf_to`` on a fresh uniform mesh."""
    s = tf_to / tf_from
    t = np.linspace(0.0, tf_from, n_nodes)
    y = res.sol(t)
    y[n_links:] /= s
    return t * s, y, res.p


#: Swing-up times (s) the continuation starts from, with the guess used there.
CONTINUATION_ANCHORS = ((2.2, "monotone"), (2.8, "preswing"))


def solve_inversion(tf: float, params: PendulumParams | None = None, *, tol: float = 1e-6,
                    max_nodes: int = 3000, select: str = "first",
                    guess: Trajectory | None = None, continuation_step: float = 0.1,
                    solver: str = "collocation", winding=None) -> Trajectory:
    """Graichen's inversion-based swing-up for swing-up time ``tf``.

    Starts are tried in order: the generic guesses of
    :meth:`InversionProblem.generic_guess` (``"monotone"``, then
    ``"preswing"``) directly at ``tf``; if neither converges, continuation in
    t_f (steps of ``continuation_step``) from the anchors in
    ``CONTINUATION_ANCHORS``. The paper's p values are never used.

    Parameters
    ----------
    tf : float
        Swing-up time (s).
    params : PendulumParams, optional
        The model (default: the paper's DIP).
    tol : float
        Bound on every mesh interval's relative RMS residual of the dense
        solution, ``(y' - F) / (1 + |F|)``, the measure both solvers use (scipy's
        ``solve_bvp`` defines it); boundary conditions are met to 1e-10.
    max_nodes : int
        Mesh size limit per solve.
    select : {"first", "best"}
        Return the first converged direct start, or the one of lowest effort
        among all direct starts.
    guess : Trajectory, optional
        An inversion-based trajectory (any t_f) to start from instead, rescaled in time.
    continuation_step : float
        Largest t_f step (s) of the continuation.
    solver : {"collocation", "scipy"}
        Gauss-Legendre collocation (:mod:`controllers.optimal._collocation`, 7 points
        per interval, the default) or scipy's ``solve_bvp`` with the exact
        Jacobians; both bound the same relative RMS residual by ``tol``.
    winding : sequence of odd int, optional
        The end state th_i(t_f) = pi w_i (:mod:`controllers.optimal.winding`); default
        (1, ..., 1), the paper's; with ``guess``, the guess's.

    Returns
    -------
    Trajectory
        ``method="inversion"``, no costate; ``extra["p_inversion"]`` holds
        p_1..p_2N (m), ``extra["winding"]`` the end winding;
        ``settings["start"]`` says which start converged.

    Raises
    ------
    SolverDidNotConverge
        If no start converged.
    """
    tf = check_tf(tf)
    if solver not in SOLVERS:
        raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
    if select not in ("first", "best"):
        raise ValueError(f"select must be 'first' or 'best', got {select!r}")
    params = params if params is not None else PendulumParams()
    prob = _problem(params)
    n = prob.n_links
    t0 = time.perf_counter()
    last = [None]

    if winding is None:
        winding = (winding_of(guess.x[-1], n) if guess is not None else paper_winding(n))
    winding = check_winding(winding, n)

    def attempt(tf_, start):
        method = prob.solve_collocation if solver == "collocation" else prob.solve_bvp
        res = method(tf_, *start, tol=tol, max_nodes=max_nodes, winding=winding)
        last[0] = res
        return res if res.status == 0 else None

    found = []  # (trajectory, start description)
    if guess is not None:
        if guess.method != "inversion" or "p_inversion" not in guess.extra:
            raise ValueError("guess must be an inversion-based Trajectory")
        s = tf / guess.tf
        y_g = np.vstack([guess.x[:, 1:n + 1].T, guess.x[:, n + 2:].T])
        y_g[n:] /= s
        res = attempt(tf, (guess.t * s, y_g, np.asarray(guess.extra["p_inversion"], float)))
        if res is not None:
            found.append((res, f"guess from tf={guess.tf:g}"))
    else:
        for kind in GUESS_KINDS:
            res = attempt(tf, prob.generic_guess(tf, kind, winding=winding))
            if res is not None:
                found.append((res, kind))
                if select == "first":
                    break
        if not found:
            anchors = sorted(CONTINUATION_ANCHORS, key=lambda a: abs(a[0] - tf))
            for anchor, kind in anchors:
                current = attempt(anchor, prob.generic_guess(anchor, kind, winding=winding))
                tf_cur = anchor
                steps = max(1, int(np.ceil(abs(tf - anchor) / continuation_step)))
                for tf_next in np.linspace(anchor, tf, steps + 1)[1:]:
                    if current is None:
                        break
                    current = attempt(tf_next, _resampled(current, n, tf_cur, tf_next))
                    tf_cur = tf_next
                if current is not None:
                    found.append((current, f"continuation from tf={anchor:g} ({kind})"))
                    break
    if not found:
        res = last[0]
        raise SolverDidNotConverge("inversion", tf, float(np.max(res.rms_residuals))
                                   if res.rms_residuals is not None else float("nan"),
                                   res.x.size, res.message)
    settings = {"solver": solver, "tol": tol, "max_nodes": max_nodes, "select": select,
                "solve_seconds": time.perf_counter() - t0}
    candidates = []
    for res, start in found:
        candidates.append(prob.to_trajectory(tf, res, dict(settings, start=start,
                                                           mesh_nodes=int(res.x.size)),
                                             winding))
    return min(candidates, key=lambda tr: tr.cost)
