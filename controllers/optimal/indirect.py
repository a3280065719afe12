"""The indirect (Pontryagin) solution of the minimum-effort swing-up (the paper's Sections 2-3).

Minimise J = int_0^tf 0.5 u^2 dt subject to x' = f(x, u), hanging at rest at
t = 0 and upright at rest at t = t_f. With H = 0.5 u^2 + lambda' f(x, u)::

    dH/du = 0            ->  u* = -B(x)' lambda,     B = df/du = [0; D^-1 e_0]
                             (the paper's Eqs. (14), (24));
    x'      =  f(x, u*)      (Eq. (20)),
    lambda' = -(df/dx)' lambda   at u = u*   (Eq. (23)),

a TPBVP of 4(N+1) equations with the 4(N+1) boundary conditions (25) on x and
none on lambda. The right-hand side and its exact Jacobian are CasADi functions
of z = [x, lambda] (evaluated vectorised over the mesh), handed to scipy's
``solve_bvp`` as ``fun_jac`` and ``bc_jac``.

Costate initial guess
---------------------
The inversion-based trajectory (x_g, u_g) gives no costate. Along it, the
costate equation with u frozen is linear, lambda' = -A(t)' lambda with
A = df/dx(x_g, u_g), so every candidate costate is lambda(t) = Phi(t) lambda_0
with Phi' = -A' Phi, Phi(0) = I. lambda_0 is the least-squares fit of the
optimality condition u_g(t) = -B(t)' Phi(t) lambda_0 over [0, t_f]
(:func:`fit_costate`; Phi by fixed-step Runge-Kutta, vectorised). This is not
only a heuristic: for the problem linearised about the guess,
(d x)' = A dx + B du with dx(0) = dx(t_f) = 0, the minimum-effort control is
exactly the L2 projection of u_g onto {-B' Phi lambda_0}, i.e. this fit, so
the initial (x_g, lambda) is one Newton-like step from the guess towards the
optimum and consistent with it. The collocation solver converges from it at
t_f = 2.2 s (scipy's solve_bvp does not: it needs the direct seed, see
:mod:`controllers.optimal.swingup`).
"""

from __future__ import annotations

import time
from functools import lru_cache

import casadi as ca
import numpy as np
from scipy.integrate import solve_bvp

from dip_env.model import ChainDynamics, PendulumParams

from controllers.errors import SolverDidNotConverge
from controllers.optimal._bvp import (BatchEvaluator, batch_jacobian, check_tf,
                   constant_jacobian_rows, effort_quadrature, jit_compiled, model_dynamics)
from controllers.optimal._collocation import GaussCollocation
from controllers.optimal.trajectory import Trajectory
from controllers.optimal.winding import check_winding, end_state, paper_winding, winding_of

__all__ = ["IndirectProblem", "SolverDidNotConverge", "solve_indirect", "fit_costate",
           "SOLVERS", "COLLOCATION_STAGES"]

#: The TPBVP solvers: our Gauss-Legendre collocation (default) and scipy's solve_bvp.
SOLVERS = ("collocation", "scipy")
#: Gauss points per interval of the default solver (order 14 at the nodes, stage order 7).
COLLOCATION_STAGES = 7
#: Length (s) of an interval of the default initial mesh (20 intervals at t_f = 2.2 s).
INTERVAL_SECONDS = 0.11


class IndirectProblem:
    """The Pontryagin TPBVP for an N-link chain, built once per model.

    Parameters
    ----------
    params : PendulumParams, optional
        The model (default: the paper's DIP).

    Attributes
    ----------
    n_state : int
        2(N+1), the number of states; the TPBVP has twice as many unknowns.
    """

    def __init__(self, params: PendulumParams | None = None):
        self.params = params if params is not None else PendulumParams()
        self.dynamics = ChainDynamics(self.params)
        n = self.n_state = self.params.n_state
        x = ca.SX.sym("x", n)
        lam = ca.SX.sym("lam", n)
        u = ca.SX.sym("u")
        # The model folded in for a shipped pendulum, else its lumped parameters as the
        # functions' last input (model_dynamics: a new pendulum compiles nothing).
        f, consts, self._values = model_dynamics(self.params, x, u)
        B = ca.jacobian(f, u)
        u_opt = -ca.dot(B, lam)
        hamiltonian = 0.5 * u ** 2 + ca.dot(lam, f)
        lam_dot = -ca.gradient(hamiltonian, x)
        z = ca.vertcat(x, lam)
        rhs = ca.substitute(ca.vertcat(f, lam_dot), u, u_opt)
        # ca.cse merges repeated subexpressions (the same operations, computed once: the
        # same values, about a tenth fewer operations).
        self._rhs = ca.Function("tpbvp_rhs", [z, *consts], [ca.cse(rhs)])
        jac = ca.jacobian(rhs, z)
        self._rhs_jac = ca.Function("tpbvp_jac", [z, *consts], [jac])
        # The Jacobian is sparse (about a third of its entries): the solvers take its
        # structural nonzeros as a dense (nnz, m) array, much cheaper to convert.
        self.jacobian_sparsity = tuple(np.array(a, dtype=int)
                                       for a in jac.sparsity().get_triplet())
        self._rhs_jac_nz = ca.Function("tpbvp_jac_nz", [z, *consts], [ca.cse(jac.nz[:])])
        # x' = v for the positions, and the costates of cyclic coordinates: rows the
        # collocation solver eliminates from its Newton blocks.
        self.linear_rows = constant_jacobian_rows(rhs, z, consts)
        self._rhs_expression = (z, ca.cse(rhs)) + ((None, None, consts[0]) if consts else ())
        self._u = ca.Function("u_opt", [z, *consts], [ca.cse(u_opt)])
        # What the solvers evaluate on hundreds of points per call: compiled once here
        # (see jit_compiled), never swapped afterwards.
        fixed = self._values
        self._rhs_batch = BatchEvaluator(jit_compiled(self._rhs), fixed)
        self._rhs_jac_nz_batch = BatchEvaluator(jit_compiled(self._rhs_jac_nz), fixed)
        self._u_batch = BatchEvaluator(jit_compiled(self._u), fixed)
        self._hamiltonian = ca.Function("H", [z, *consts], [ca.substitute(hamiltonian, u, u_opt)])
        # dH/du at an arbitrary u, to check the stationarity condition along a solution.
        self._dH_du = ca.Function("dH_du", [z, u, *consts], [ca.gradient(hamiltonian, u)])
        self._jac_xu_dense = BatchEvaluator(jit_compiled(ca.Function(
            "AB_dense", [x, u, *consts], [ca.densify(ca.vec(ca.jacobian(f, x))), ca.densify(B)])),
            fixed)
        self.start = self.dynamics.hanging_state
        self.end = self.dynamics.upright_state
        dza, dzb = self.bc_jacobian()
        self._collocation = self._collocation_solver(
            (dza, dzb, np.zeros((2 * n, 0)), np.concatenate([self.start, self.end])),
            COLLOCATION_STAGES)

    def _collocation_solver(self, bc, stages: int) -> GaussCollocation:
        col = GaussCollocation(
            lambda _t, zz, _p: self.rhs(zz),
            lambda _t, zz, _p: (self.rhs_jacobian_nonzeros(zz), None),
            bc, stages=stages, jac_sparsity=self.jacobian_sparsity,
            linear_rows=self.linear_rows, rhs_expression=self._rhs_expression)
        return col.bound(constants=self._values[0]) if self._values else col

    # --- vectorised evaluation (z has shape (2n, m)) -----------------------------------
    def rhs(self, z):
        """[x', lambda'] at z = [x, lambda], shape (2n, m)."""
        return np.asarray(self._rhs_batch(z))

    def rhs_jacobian(self, z):
        """Exact d(rhs)/dz, shape (2n, 2n, m)."""
        return batch_jacobian(self._rhs_jac(z, *self._values), n_rows=2 * self.n_state,
                              n_cols=2 * self.n_state)

    def rhs_jacobian_nonzeros(self, z):
        """The structural nonzeros of d(rhs)/dz, shape (nnz, m), in the order of
        ``jacobian_sparsity`` (rows, cols)."""
        return np.asarray(self._rhs_jac_nz_batch(z))

    def control(self, z):
        """u* = -B(x)' lambda (N), shape (m,)."""
        return np.asarray(self._u_batch(z)).ravel()

    def hamiltonian(self, z):
        """H(x, lambda, u*) (N^2), shape (m,)."""
        return np.asarray(self._hamiltonian(z, *self._values)).ravel()

    def dH_du(self, z, u):
        """dH/du = u + lambda' B(x) at the given controls u (m,), shape (m,)."""
        return np.asarray(self._dH_du(z, np.atleast_1d(u)[None, :], *self._values)).ravel()

    def end_state(self, winding=None) -> np.ndarray:
        """x(t_f): upright at rest with th_i = pi w_i (default winding (1, ..., 1))."""
        if winding is None:
            return self.end
        return end_state(self.params.n_links, winding)

    def bc(self, za, zb, winding=None):
        """Residuals of Eq. (25): x(0) - x_start and x(tf) - x_end, shape (2n,)."""
        n = self.n_state
        return np.concatenate([za[:n] - self.start, zb[:n] - self.end_state(winding)])

    def bc_jacobian(self):
        """d(bc)/dza and d(bc)/dzb, each shape (2n, 2n) (constant: the conditions are linear)."""
        n = self.n_state
        dza = np.zeros((2 * n, 2 * n))
        dzb = np.zeros((2 * n, 2 * n))
        dza[:n, :n] = np.eye(n)
        dzb[n:, :n] = np.eye(n)
        return dza, dzb

    # --- solving -----------------------------------------------------------------------
    def solve_bvp(self, t, z, *, tol=1e-6, max_nodes=10000, exact_jacobian=True,
                  winding=None):
        """One ``solve_bvp`` run from mesh t (m,) and guess z (2n, m); scipy's result."""
        dza, dzb = self.bc_jacobian()
        kwargs = dict(tol=tol, max_nodes=max_nodes, bc_tol=1e-10)
        if exact_jacobian:
            kwargs.update(fun_jac=lambda _t, zz: self.rhs_jacobian(zz),
                          bc_jac=lambda za, zb: (dza, dzb))
        return solve_bvp(lambda _t, zz: self.rhs(zz), lambda za, zb: self.bc(za, zb, winding),
                         t, z, **kwargs)

    def collocation(self, stages: int = COLLOCATION_STAGES, winding=None) -> GaussCollocation:
        """The Gauss-Legendre collocation solver of this TPBVP for an end winding (default
        (1, ..., 1)). The default stage count's is built with the problem and shared
        (other windings are bound to a copy); another stage count is built on request."""
        col = self._collocation
        if stages != COLLOCATION_STAGES:
            col = self._collocation_solver((col.bc_a, col.bc_b, col.bc_p, col.bc_c), stages)
        if winding is None:
            return col
        return col.bound(bc_c=np.concatenate([self.start, self.end_state(winding)]))

    def collocation_trajectory(self, tf, res, settings, extra) -> Trajectory:
        """Trajectory of a converged collocation result.

        Sampled at 3 (s + 1) equally spaced times per interval, so that the
        Trajectory's cubic Hermite interpolation reproduces the degree-s
        collocation polynomials to far below the solver's tolerance.
        """
        n = self.n_state
        t = res.uniform_times(3 * (res.values.shape[1]))
        z = res(t)
        zp = self.rhs(z)
        cost = effort_quadrature(res.mesh, lambda tq: self.control(res(tq)))
        return Trajectory(t=t, x=z[:n].T, u=self.control(z), costate=z[n:].T, x_dot=zp[:n].T,
                          costate_dot=zp[n:].T, params=self.params, tf=tf, cost=cost,
                          max_residual=res.max_residual, method="indirect",
                          settings=settings, extra=extra)

    def to_trajectory(self, tf, res, settings, extra) -> Trajectory:
        """Trajectory of a converged solve_bvp result (nodes and slopes of its spline)."""
        n = self.n_state
        z, zp = res.y, res.yp
        u = self.control(z)
        cost = effort_quadrature(res.x, lambda tq: self.control(res.sol(tq)))
        return Trajectory(t=res.x, x=z[:n].T, u=u, costate=z[n:].T, x_dot=zp[:n].T,
                          costate_dot=zp[n:].T, params=self.params, tf=tf, cost=cost,
                          max_residual=float(np.max(res.rms_residuals)), method="indirect",
                          settings=settings, extra=extra)


@lru_cache(maxsize=8)
def _problem(params: PendulumParams) -> IndirectProblem:
    return IndirectProblem(params)


def fit_costate(guess: Trajectory, t, problem: IndirectProblem | None = None,
                max_step: float | None = None) -> np.ndarray:
    """Costates consistent with a state-control guess, by the linearised least-squares fit.

    The transition matrix of lambda' = -A(t)' lambda along the guess is
    integrated by the classical Runge-Kutta method with steps of at most
    ``max_step`` between the requested times (A evaluated at all stage times in
    one vectorised call, the step propagators formed in one batch), then
    lambda_0 is the weighted least-squares fit of the guess's control.

    Parameters
    ----------
    guess : Trajectory
        Any trajectory with a control (e.g. the inversion-based one).
    t : ndarray, shape (m,)
        Increasing times (s) in [0, guess.tf] at which the costate is wanted;
        also the fit's sample points.
    problem : IndirectProblem, optional
        Reused if given.
    max_step : float, optional
        Largest Runge-Kutta step (s); default ``guess.tf / 400``.

    Returns
    -------
    ndarray, shape (2(N+1), m)
        lambda(t) = Phi(t) lambda_0, lambda_0 minimising
        int (u_g + B' Phi lambda_0)^2 dt (trapezoidal weights on ``t``).
    """
    prob = problem if problem is not None else _problem(guess.params)
    n = prob.n_state
    t = np.asarray(t, float)
    if t.ndim != 1 or t.size < 2 or np.any(np.diff(t) <= 0):
        raise ValueError("t must be an increasing 1-D array of at least two times")
    max_step = guess.tf / 400 if max_step is None else float(max_step)
    if not max_step > 0:
        raise ValueError(f"max_step must be positive, got {max_step!r}")
    # Runge-Kutta grid: every requested time is a grid point, sub[i] equal steps between
    # t[i] and t[i+1] (the points np.linspace(t[i], t[i+1], sub[i] + 1) gives, vectorised).
    dt = np.diff(t)
    sub = np.maximum(1, np.ceil(dt / max_step).astype(int))
    within = (np.arange(sub.sum()) - np.repeat(np.cumsum(sub) - sub, sub)).astype(float)
    grid = np.concatenate([within * np.repeat(dt / sub, sub) + np.repeat(t[:-1], sub), t[-1:]])
    h = np.diff(grid)
    stage_t = np.concatenate([grid, grid[:-1] + 0.5 * h])
    A_vec, B_all = prob._jac_xu_dense(guess.state(stage_t).T, guess.control(stage_t)[None, :])
    # Column c of A_vec is vec(A) (column-major), so reshaping it row-major gives A'.
    L = -np.asarray(A_vec).T.reshape(-1, n, n)  # lambda' = L lambda, L = -A'
    B_all = np.asarray(B_all)
    n_grid = grid.size
    L0, L1, Lm = L[:n_grid - 1], L[1:n_grid], L[n_grid:]
    eye = np.eye(n)[None]
    hh = h[:, None, None]
    K1 = L0
    K2 = Lm @ (eye + 0.5 * hh * K1)
    K3 = Lm @ (eye + 0.5 * hh * K2)
    K4 = L1 @ (eye + hh * K3)
    P = eye + hh / 6.0 * (K1 + 2.0 * K2 + 2.0 * K3 + K4)  # one-step propagators
    phis = np.empty((n_grid, n, n))
    phis[0] = np.eye(n)
    for k in range(n_grid - 1):
        np.matmul(P[k], phis[k], out=phis[k + 1])
    at_t = np.concatenate([[0], np.cumsum(sub)])
    phis = phis[at_t]
    rows = np.einsum("im,mij->mj", B_all[:, at_t], phis)  # B' Phi, (m, n)
    weights = np.zeros(t.size)
    weights[:-1] += 0.5 * dt
    weights[1:] += 0.5 * dt
    sw = np.sqrt(weights)
    lam0, *_ = np.linalg.lstsq(-rows * sw[:, None], guess.control(t) * sw, rcond=None)
    return np.einsum("mij,j->im", phis, lam0)


def solve_indirect(guess: Trajectory, *, tf: float | None = None, costate=None,
                   tol: float = 1e-6, max_nodes: int = 10000, n_nodes: int = 101,
                   exact_jacobian: bool = True, start: str | None = None,
                   winding=None, solver: str = "collocation", n_intervals: int | None = None,
                   stages: int = COLLOCATION_STAGES, max_iter: int = 30) -> Trajectory:
    """Solve the Pontryagin TPBVP from a guess trajectory.

    Two solvers of the same TPBVP (the same necessary conditions, the same
    residual measure: the RMS relative ODE residual of the dense solution on
    every interval, as scipy computes it):

    ``"collocation"`` (default)
        Gauss-Legendre collocation with ``stages`` points per interval
        (:class:`controllers.optimal._collocation.GaussCollocation`): damped Newton with
        the exact CasADi Jacobian, collocation unknowns eliminated interval by
        interval, mesh refinement by splitting the intervals above ``tol``.
        Starts on ``n_intervals`` uniform intervals.
    ``"scipy"``
        ``scipy.integrate.solve_bvp`` (the bvp4c analogue; 3-point Lobatto
        collocation, C1 cubic spline) from ``n_nodes`` uniform nodes, with the
        exact Jacobians or, ``exact_jacobian=False``, its finite differences.

    Parameters
    ----------
    guess : Trajectory
        Initial state (and control) guess; its ``params`` define the model.
        Its costate is used if it has one (e.g. the direct method's
        multipliers), otherwise :func:`fit_costate` supplies one.
    tf : float, optional
        Swing-up time (s); default ``guess.tf`` (the guess is stretched in time
        otherwise).
    costate : ndarray, shape (2(N+1), n_nodes), optional
        Explicit costate guess on ``n_nodes`` uniform times in [0, tf].
    tol : float
        Bound on the relative RMS residual of every interval.
    max_nodes : int
        Limit on the number of mesh nodes (collocation: nodes plus Gauss points).
    n_nodes : int
        Size of scipy's uniform initial mesh (and of an explicit ``costate``).
    exact_jacobian : bool
        scipy solver only: CasADi Jacobians (default) or finite differences.
    start : str, optional
        Label of the start, stored in ``extra["start"]``.
    winding : sequence of odd int, optional
        The end state th_i(t_f) = pi w_i (:mod:`controllers.optimal.winding`); default
        the winding the guess ends in.
    solver : {"collocation", "scipy"}
    n_intervals : int, optional
        Collocation solver: intervals of the initial uniform mesh; default
        one per ``INTERVAL_SECONDS`` of t_f, at least 20 (Newton on a mesh too
        coarse for a long swing-up diverges before any refinement).
    stages : int
        Collocation solver: Gauss points per interval.
    max_iter : int
        Collocation solver: Newton iterations per mesh before it gives up.

    Returns
    -------
    Trajectory
        ``method="indirect"`` with costates; ``settings["solver"]`` says which,
        ``extra["winding"]`` the end state's winding.

    Raises
    ------
    SolverDidNotConverge
        If the solver fails (diagnostics attached).
    """
    if not isinstance(guess, Trajectory):
        raise TypeError(f"guess must be a Trajectory, got {type(guess).__name__}")
    if solver not in SOLVERS:
        raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
    tf = guess.tf if tf is None else check_tf(tf)
    if n_nodes < 3:
        raise ValueError(f"n_nodes must be at least 3, got {n_nodes}")
    if n_intervals is None:
        n_intervals = max(20, int(round(tf / INTERVAL_SECONDS)))
    if int(n_intervals) != n_intervals or n_intervals < 1:
        raise ValueError(f"n_intervals must be a positive integer, got {n_intervals!r}")
    prob = _problem(guess.params)
    n = prob.n_state
    n_links = guess.params.n_links
    winding = check_winding(winding_of(guess.x[-1], n_links) if winding is None else winding,
                            n_links)
    t0 = time.perf_counter()
    scale = tf / guess.tf
    t = np.linspace(0.0, tf, n_nodes)
    if costate is not None:
        lam = np.asarray(costate, float)
        if lam.shape != (n, n_nodes):
            raise ValueError(f"costate must have shape ({n}, {n_nodes}), got {lam.shape}")
        lam_source = "given"
    elif guess.costate is not None:
        lam = None
        lam_source = "guess costate"
    else:
        # Only a starting guess: a coarse Runge-Kutta step is plenty.
        lam = fit_costate(guess, t / scale, prob, max_step=guess.tf / 100)
        lam_source = "least-squares fit"

    def z_guess(tt):
        x = guess.state(tt / scale).T
        x[n // 2:] /= scale
        if lam is None:
            return np.vstack([x, guess.costate_at(tt / scale).T])
        return np.vstack([x, np.array([np.interp(tt, t, row) for row in lam])])

    settings = {"solver": solver, "tol": tol, "max_nodes": max_nodes,
                "costate_guess": lam_source, "guess_method": guess.method}
    extra = {"start": start if start is not None else guess.method, "guess_cost": guess.cost,
             "winding": list(winding)}
    if "p_inversion" in guess.extra:
        extra["p_inversion"] = list(guess.extra["p_inversion"])
    if solver == "collocation":
        col = prob.collocation(stages, None if winding == paper_winding(n_links) else winding)
        max_intervals = max(1, (max_nodes - 1) // (stages + 1))
        k0 = min(int(n_intervals), max_intervals)
        res = col.solve(np.linspace(0.0, tf, k0 + 1), z_guess, tol=tol,
                        max_intervals=max_intervals, max_iter=max_iter)
        seconds = time.perf_counter() - t0
        if not res.converged:
            raise SolverDidNotConverge("indirect", tf, res.max_residual,
                                       res.mesh.size, res.message)
        settings.update(stages=stages, initial_intervals=k0, intervals=res.mesh.size - 1,
                        mesh_nodes=int(res.sample_times().size),
                        trajectory_samples=int(res.mesh.size - 1) * 3 * (stages + 1) + 1,
                        newton_iterations=res.newton_iterations,
                        jacobian_evaluations=res.jacobian_evaluations, meshes=res.meshes,
                        solve_seconds=seconds)
        return prob.collocation_trajectory(tf, res, settings, extra)
    res = prob.solve_bvp(t, z_guess(t), tol=tol, max_nodes=max_nodes,
                         exact_jacobian=exact_jacobian, winding=winding)
    seconds = time.perf_counter() - t0
    if res.status != 0:
        resid = float(np.max(res.rms_residuals)) if res.rms_residuals is not None else float("nan")
        raise SolverDidNotConverge("indirect", tf, resid, res.x.size, res.message)
    settings.update(initial_nodes=n_nodes, exact_jacobian=exact_jacobian,
                    mesh_nodes=int(res.x.size), solve_seconds=seconds)
    return prob.to_trajectory(tf, res, settings, extra)
