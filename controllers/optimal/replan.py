"""Re-planning the rest of a swing-up from a measured state for an identified model.

The same minimum-effort problem as :mod:`controllers.optimal.direct`, min int 0.5 u^2 dt,
but from an arbitrary state x0 to the upright over a horizon T, with the model's
lumped parameters theta (:func:`dip_env.model.lumped_parameters`) as NLP
parameters, so one NLP, built once per mesh, serves every identified model.
The force is bounded by the actuator limit and the cart by a margin inside the
track, which the unconstrained optimum need not respect once the model changes.
Hermite-Simpson collocation, solved by IPOPT with exact CasADi derivatives and
warm-started from the remainder of the current reference; the multipliers come from the
re-plan of the reference itself (:func:`reference_duals`), solved before the episode.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from dip_env.model import (PendulumParams, accelerations_from_terms, lumped_parameter_names,
                           lumped_parameters, lumped_terms)

from controllers.errors import SolverDidNotConverge
from controllers.optimal._bvp import (CLOCKED_OPTIMIZATION, JIT_BUILD_SECONDS, JIT_SOURCE,
                                      jit_available, shared_library)
from controllers.optimal._hermite_simpson import HermiteSimpsonMesh
from controllers.optimal.trajectory import Trajectory
from controllers.optimal.winding import check_winding, end_state, winding_of

__all__ = ["MAX_ITERATIONS", "REFERENCE_INTERVAL", "ReplanDuals", "ReplanProblem",
           "default_interval", "mesh_intervals", "reference_duals", "replan", "replan_problem",
           "shifted_guess", "DEFAULT_CART_FRACTION", "widened_cart_limit"]

#: IPOPT's iteration limit for a re-plan, which bounds its time. Warm-started from the plan
#: being tracked, every re-plan that converged took at most 13 iterations (281 re-plans of
#: ``tvlqr-adaptive`` and ``tvlqr-rig`` on realistic, lab, harsh, hard and tip-realistic,
#: 20 trials each, with a limit of 200; docs/design/realtime.md); one held to a tighter cart
#: bound (the triple's at 0.75 m, tests/test_tip_adaptive.py) took 37. The triple's
#: infeasible re-plans of ``tvlqr-rig`` ran 38 to 200 iterations, up to 1.2 s, before IPOPT
#: gave up; past 50 a re-plan would not be ready within its lead anyway.
MAX_ITERATIONS = 50

#: The re-plan's default cart bound, as a fraction of the track's half length.
DEFAULT_CART_FRACTION = 0.9

#: Collocation interval (s) of the two-link pendulum's re-planning mesh, on which the DIP's
#: re-plans fit their leads at the 99th percentile with half of the lead to spare
#: (docs/design/realtime.md).
REFERENCE_INTERVAL = 0.01


def default_interval(n_links: int) -> float:
    """The re-planning mesh's collocation interval (s) for N links when none is set.

    :data:`REFERENCE_INTERVAL` times (n_state / 6)^3, n_state = 2(N + 1): the work of an
    IPOPT iteration per mesh node grows with the cube of the state dimension (the KKT
    system's band; measured 2.3-2.9x from N = 2 to N = 3, the cube's ratio is 2.37), so a
    pendulum of N links gets as many nodes per unit of that work as the DIP, and a re-plan
    that costs what the DIP's does. The interval does not follow the pendulum's time scale
    (:func:`controllers.derived.scaled_replan_interval`). N = 2: 10 ms; N = 3: 23.7 ms;
    N = 4: 46.3 ms.

    Parameters
    ----------
    n_links : int
        N.
    """
    return REFERENCE_INTERVAL * ((2 * int(n_links) + 2) / 6.0) ** 3


def mesh_intervals(horizon: float, n_links: int, interval: float | None = None) -> int:
    """K, the collocation intervals of a re-plan over ``horizon`` (s): one per ``interval``
    (s; default :func:`default_interval` of N), at least 20."""
    h = default_interval(n_links) if interval is None else float(interval)
    return max(20, int(round(float(horizon) / h)))


@dataclass(frozen=True)
class ReplanDuals:
    """The multipliers of a solved re-plan, a warm start for IPOPT on a re-plan near it.

    With no multipliers IPOPT starts from zero ones, so its first Hessian of the Lagrangian
    is the cost's alone, singular in the states, and its first steps are regularised and
    cut back. The multipliers of a nearby optimum give it the curvature of the dynamics from
    the first iteration (docs/design/realtime.md).

    Attributes
    ----------
    lam_x : ndarray, shape (n_w,)
        Multipliers of the variables' bounds, in :class:`ReplanProblem`'s ordering.
    lam_g : ndarray, shape (n_g,)
        Multipliers of the constraints (start state, Simpson and midpoint defects).
    n_intervals : int
        K of the mesh they belong to; they fit only a problem on the same mesh.
    """

    lam_x: np.ndarray
    lam_g: np.ndarray
    n_intervals: int


class ReplanProblem:
    """Hermite-Simpson NLP from a free start state, for parametric lumped dynamics.

    Parameters
    ----------
    n_links : int
        N.
    gravity : float
        g (m/s^2).
    n_intervals : int
        K, collocation intervals over the horizon.
    max_iterations : int
        IPOPT's iteration limit (default :data:`MAX_ITERATIONS`).
    """

    def __init__(self, n_links: int, gravity: float, n_intervals: int,
                 max_iterations: int | None = None):
        self.n_links = n = int(n_links)
        nq = n + 1
        self.n_state = nx = 2 * nq
        mesh = self._mesh = HermiteSimpsonMesh(nx, n_intervals)
        self.n_intervals = K = mesh.n_intervals
        self.n_theta = nt = len(lumped_parameter_names(n))

        xs = ca.SX.sym("x", nx)
        us = ca.SX.sym("u")
        ths = ca.SX.sym("theta", nt)
        D, b, h = lumped_terms(ths, xs[:nq], xs[nq:], float(gravity), n)
        f = self._f = ca.Function("f_lumped", [xs, us, ths],
                                  [ca.vertcat(xs[nq:], accelerations_from_terms(D, b, h, us))])

        T = ca.MX.sym("T")
        x0 = ca.MX.sym("x0", nx)
        theta = ca.MX.sym("theta", nt)
        hstep = T / K
        F = f.map(K + 1)(mesh.X, mesh.U, ca.repmat(theta, 1, K + 1))
        Fm = f.map(K)(mesh.Xm, mesh.Um, ca.repmat(theta, 1, K))
        simpson, mid = mesh.defects(F, Fm, hstep)
        cost = mesh.effort(hstep)
        w = mesh.w
        g = ca.vertcat(mesh.X[:, 0] - x0, ca.vec(simpson), ca.vec(mid))
        # Warm-started next to the optimum, IPOPT's adaptive barrier update needs about a third
        # fewer iterations than the monotone one, and MUMPS's scaling of these well-scaled
        # KKT systems costs more than it saves (docs/design/realtime.md).
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                "ipopt.tol": 1e-8, "ipopt.constr_viol_tol": 1e-8,
                "ipopt.max_iter": int(max_iterations or MAX_ITERATIONS),
                "ipopt.warm_start_init_point": "yes", "ipopt.mu_strategy": "adaptive",
                "ipopt.mumps_permuting_scaling": 0, "ipopt.mumps_scaling": 0}
        self._solver = _compiled_nlpsol(
            ca.nlpsol("replan", "ipopt",
                      {"x": w, "p": ca.vertcat(T, x0, theta), "f": cost, "g": g}, opts),
            f"replan_nlp_{n}links_{K}", opts)

    def solve(self, x0, horizon: float, params: PendulumParams, guess, *, cart_limit: float,
              force_limit: float, winding=None, duals: ReplanDuals | None = None) -> Trajectory:
        """Minimum-effort transfer from ``x0`` to the upright in ``horizon`` seconds.

        The plan of :meth:`solve_with_duals`, without the multipliers.
        """
        return self.solve_with_duals(x0, horizon, params, guess, cart_limit=cart_limit,
                                     force_limit=force_limit, winding=winding, duals=duals)[0]

    def solve_with_duals(self, x0, horizon: float, params: PendulumParams, guess, *,
                         cart_limit: float, force_limit: float, winding=None,
                         duals: ReplanDuals | None = None) -> tuple[Trajectory, ReplanDuals]:
        """Minimum-effort transfer from ``x0`` to the upright in ``horizon`` seconds, and its
        multipliers.

        Parameters
        ----------
        x0 : ndarray, shape (2(N+1),)
            Start state; angles unwrapped to the branch of the guess.
        horizon : float
            T (s).
        params : PendulumParams
            The model (only its lumped parameters enter).
        guess : callable
            ``guess(t) -> (x of shape (k, 2(N+1)), u of shape (k,))`` on [0, T].
        cart_limit : float
            ``|x|`` bound on the cart over the plan (m).
        force_limit : float
            ``|u|`` bound (N).
        winding : sequence of odd int, optional
            The upright to end in, th_i(T) = pi w_i (:mod:`controllers.optimal.winding`);
            default the one the guess ends in (that of the reference being re-planned).
        duals : ReplanDuals, optional
            IPOPT's starting multipliers, e.g. :func:`reference_duals`; default zero ones.

        Returns
        -------
        plan : Trajectory
            ``method="replan"`` on [0, T], its ``params`` = ``params``;
            ``settings["dual_warm_start"]`` says whether ``duals`` were given.
        duals : ReplanDuals
            The multipliers at the optimum.

        Raises
        ------
        SolverDidNotConverge
            If IPOPT does not report success.
        ValueError
            If ``duals`` belong to another mesh.
        """
        if params.n_links != self.n_links:
            raise ValueError(f"the problem is built for {self.n_links} links, params have {params.n_links}")
        nx, K = self.n_state, self.n_intervals
        if duals is not None and (not isinstance(duals, ReplanDuals) or duals.n_intervals != K):
            raise ValueError(f"duals must be the ReplanDuals of a re-plan on {K} intervals, got "
                             f"{getattr(duals, 'n_intervals', type(duals).__name__)}")
        x0 = np.asarray(x0, float)
        if x0.shape != (nx,) or not np.all(np.isfinite(x0)):
            raise ValueError(f"x0 must be a finite state of shape ({nx},), got {x0!r}")
        T = float(horizon)
        if not (np.isfinite(T) and T > 0):
            raise ValueError(f"horizon must be positive, got {horizon}")
        t_nodes = np.linspace(0.0, T, K + 1)
        t_mid = 0.5 * (t_nodes[:-1] + t_nodes[1:])
        Xg, Ug = guess(t_nodes)
        Xmg, Umg = guess(t_mid)
        mesh = self._mesh
        w0 = mesh.pack(Xg.T, Ug, Xmg.T, Umg)
        lbw = np.full(w0.size, -np.inf)
        ubw = np.full(w0.size, np.inf)
        cart = mesh.node_rows(0)
        lbw[cart], ubw[cart] = -cart_limit, cart_limit
        controls = mesh.control_rows()
        lbw[controls], ubw[controls] = -force_limit, force_limit
        winding = check_winding(winding_of(Xg[-1], self.n_links) if winding is None else winding,
                                self.n_links)
        end = end_state(self.n_links, winding)
        lbw[mesh.node_state_slice(K)] = ubw[mesh.node_state_slice(K)] = end
        theta = lumped_parameters(params)
        warm = {} if duals is None else {"lam_x0": duals.lam_x, "lam_g0": duals.lam_g}
        start = time.perf_counter()
        sol = self._solver(x0=np.clip(w0, lbw, ubw), p=np.concatenate([[T], x0, theta]),
                           lbx=lbw, ubx=ubw, lbg=0.0, ubg=0.0, **warm)
        stats = self._solver.stats()
        seconds = time.perf_counter() - start
        wopt = np.asarray(sol["x"]).ravel()
        viol = float(np.max(np.abs(np.asarray(sol["g"]).ravel())))
        if not stats["success"]:
            raise SolverDidNotConverge("replan", T, viol, K + 1, stats["return_status"])
        t_all, x_all, u_all = HermiteSimpsonMesh.interleave(t_nodes, *mesh.unpack(wopt))
        # The state derivative from the NLP's own model, so the trajectory need not build one.
        x_dot = np.asarray(self._f(x_all.T, u_all[None, :], theta)).T
        plan = Trajectory(t=t_all, x=x_all, u=u_all, x_dot=x_dot, params=params, tf=T,
                          cost=float(sol["f"]),
                          max_residual=viol, method="replan",
                          settings={"n_intervals": K, "ipopt_iterations": int(stats["iter_count"]),
                                    "ipopt_status": stats["return_status"], "solve_seconds": seconds,
                                    "cart_limit": cart_limit, "dual_warm_start": duals is not None},
                          extra={"winding": list(winding)})
        return plan, ReplanDuals(np.asarray(sol["lam_x"]).ravel(), np.asarray(sol["lam_g"]).ravel(), K)


def _compiled_nlpsol(solver: ca.Function, stem: str, opts: dict) -> ca.Function:
    """``solver`` with its NLP functions compiled to machine code, or ``solver`` itself.

    IPOPT spends most of a re-plan evaluating the constraint Jacobian and the Lagrangian's
    Hessian; compiled, they run 2-3 times faster than in CasADi's virtual machine, with the
    same results. The library is cached by a hash of its code
    (:func:`controllers.optimal._bvp.shared_library`): the first build takes a few
    seconds per N and mesh, later processes load it. Without a compiler, with
    ``DIP_SWINGUP_JIT=0`` or on any failure, the uncompiled solver is returned.
    """
    if not jit_available():
        return solver
    start = time.perf_counter()
    try:
        gen = ca.CodeGenerator(stem + ".c", {"with_header": False})
        gen.add(solver.oracle())
        for name in ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l", "nlp_grad"):
            gen.add(solver.get_function(name))
        path, cached = shared_library(stem, gen.dump(), optimization=CLOCKED_OPTIMIZATION)
        compiled = ca.nlpsol(solver.name(), "ipopt", path, opts)
    except Exception:  # noqa: BLE001 - any failure means: use the VM version
        return solver
    JIT_BUILD_SECONDS[stem] = time.perf_counter() - start
    JIT_SOURCE[stem] = "cached" if cached else "compiled"
    return compiled


@lru_cache(maxsize=8)
def _problem(n_links: int, gravity: float, n_intervals: int) -> ReplanProblem:
    return ReplanProblem(n_links, gravity, n_intervals)


def shifted_guess(trajectory: Trajectory, t_start: float):
    """The remainder of ``trajectory`` after ``t_start`` as a guess on [0, t_f - t_start]."""
    def guess(t):
        tt = np.asarray(t, float) + t_start
        return trajectory.state(tt), trajectory.control(tt)
    return guess


def widened_cart_limit(cart_limit: float, x_start: float, path, track_half_length: float
                       ) -> float:
    """A re-plan's cart bound (m), widened to what the re-plan must hold.

    A bound behind the cart's predicted start makes the re-plan infeasible from its start; one
    inside the path being re-planned makes it reshape the path under the bound, which the
    cart, heading for the end of the track, often cannot. IPOPT then runs to its iteration
    limit and the plan being tracked goes on. That happens where a reference passes close to
    the end of the track, as a long-armed pendulum's on a short track may. So the bound is
    widened to them; the track still bounds it. Where neither reaches it, ``cart_limit`` is
    returned as it is.

    Parameters
    ----------
    cart_limit : float
        The bound asked for (m).
    x_start : float
        The cart's position at the re-plan's start (m).
    path : array_like, shape (m,)
        The cart's positions along the guess (m).
    track_half_length : float
        The track's half length (m).
    """
    return min(max(float(cart_limit), abs(float(x_start)), float(np.max(np.abs(path)))),
               float(track_half_length))


def replan(x0, horizon: float, params: PendulumParams, guess, *, n_intervals: int | None = None,
           cart_limit: float | None = None, force_limit: float | None = None,
           winding=None, duals: ReplanDuals | None = None) -> Trajectory:
    """Re-plan the swing-up's remainder (cached NLP per N, g and mesh).

    Parameters
    ----------
    x0 : ndarray, shape (2(N+1),)
        Start state.
    horizon : float
        Time left to reach the upright (s).
    params : PendulumParams
        Model to plan for, e.g. ``params_from_lumped(identified, nominal)``.
    guess : callable
        See :meth:`ReplanProblem.solve`; :func:`shifted_guess` gives one.
    n_intervals : int, optional
        Default :func:`mesh_intervals` (one interval per :func:`default_interval` of N).
    cart_limit : float, optional
        Default :data:`DEFAULT_CART_FRACTION` of ``params.track_half_length``.
    force_limit : float, optional
        Default ``params.force_limit``.
    winding : sequence of odd int, optional
        The upright to end in; default the guess's (see :meth:`ReplanProblem.solve`).
    duals : ReplanDuals, optional
        IPOPT's starting multipliers (:func:`reference_duals`); default zero ones.

    Returns
    -------
    Trajectory
    """
    cart = (DEFAULT_CART_FRACTION * params.track_half_length if cart_limit is None
            else float(cart_limit))
    force = params.force_limit if force_limit is None else float(force_limit)
    return replan_problem(params, horizon, n_intervals).solve(
        x0, horizon, params, guess, cart_limit=cart, force_limit=force, winding=winding,
        duals=duals)


def reference_duals(trajectory: Trajectory, t_start: float, n_intervals: int, *,
                    cart_limit: float) -> ReplanDuals | None:
    """The multipliers of the re-plan of ``trajectory`` from its own state at ``t_start``.

    The re-plan of the reference's remainder for the reference's own model, the one a
    controller would make if the pendulum were nominal, solved once before the episode. Its
    multipliers start IPOPT on the re-plans the episode makes, whose models and start states
    lie near it. The triple's re-plans on ``tip-realistic`` then took 4-6 IPOPT iterations
    where zero multipliers took 6-11, the DIP's on ``lab`` 4-11 where they took 5-12, to the
    same optimum (docs/design/realtime.md).

    Parameters
    ----------
    trajectory : Trajectory
        The reference being tracked, on [0, t_f].
    t_start : float
        Where the re-plan starts (s), 0 <= t_start < t_f.
    n_intervals : int
        K of the re-plans' mesh.
    cart_limit : float
        The re-plans' cart bound (m).

    Returns
    -------
    ReplanDuals or None
        None where that re-plan does not converge (the re-plans then start from zero
        multipliers).
    """
    params = trajectory.params
    horizon = float(trajectory.tf) - float(t_start)
    guess = shifted_guess(trajectory, float(t_start))
    try:
        return replan_problem(params, horizon, n_intervals).solve_with_duals(
            trajectory.state(float(t_start)), horizon, params, guess, cart_limit=cart_limit,
            force_limit=params.force_limit)[1]
    except SolverDidNotConverge:
        return None


def replan_problem(params: PendulumParams, horizon: float, n_intervals: int | None = None
                   ) -> ReplanProblem:
    """The cached NLP :func:`replan` uses for this N, g and horizon (s); building it takes ~0.2 s,
    so a controller builds it before the episode."""
    K = int(n_intervals) if n_intervals is not None else mesh_intervals(horizon, params.n_links)
    return _problem(params.n_links, float(params.gravity), K)

