"""Direct transcription of the minimum-effort swing-up: Hermite-Simpson collocation.

The independent cross-check of the indirect solution. On a uniform mesh of K
intervals (h = t_f / K) the states X_k and controls U_k at the nodes and the
midpoint values X_m, U_m are unknowns (separated Hermite-Simpson form):

    X_m     = (X_k + X_{k+1}) / 2 + h/8 (f_k - f_{k+1}),
    X_{k+1} = X_k + h/6 (f_k + 4 f_m + f_{k+1}),
    J       = sum_k h/6 (0.5 U_k^2 + 2 U_m^2 + 0.5 U_{k+1}^2),

with X_0 hanging at rest and X_K upright at rest, solved by IPOPT with exact
CasADi derivatives. The method is fourth order: the error of J falls like h^4.
The multipliers nu_k of the Simpson defects estimate the Pontryagin costate at
the interval midpoints, lambda(t_{k+1/2}) ~ -nu_k (the Lagrangian J + nu' g gives
U = B' nu where Pontryagin gives u = -B' lambda).
"""

from __future__ import annotations

import time
from dataclasses import replace
from functools import lru_cache

import casadi as ca
import numpy as np

from dip_env.model import ChainDynamics, PendulumParams

from controllers.errors import SolverDidNotConverge
from controllers.optimal._bvp import check_tf
from controllers.optimal._hermite_simpson import HermiteSimpsonMesh
from controllers.optimal.trajectory import Trajectory
from controllers.optimal.winding import check_winding, end_state, paper_winding, winding_of

__all__ = ["DirectCollocation", "held_on_track", "solve_direct"]


class DirectCollocation:
    """The Hermite-Simpson NLP for one model and mesh size, built once.

    Parameters
    ----------
    params : PendulumParams, optional
        The model (default: the paper's DIP).
    n_intervals : int
        K, the number of collocation intervals.
    expand : bool
        True (the default) expands the NLP's functions into scalar (SX) expressions before
        IPOPT sees them: the same extremals (costs equal to 1e-13 relative) in 0.45-0.7 of
        the time per solve (docs/design/solver_speed.md). IPOPT spends most of a solve
        evaluating the constraint Jacobian and the Lagrangian's Hessian, which the matrix
        (MX) virtual machine does with much overhead per operation. Building costs 0.2-1 s
        more per model and mesh (:func:`solve_direct` caches it). False keeps the MX form,
        which ``benchmarks/bench_solver.py`` times beside it.
    """

    def __init__(self, params: PendulumParams | None = None, n_intervals: int = 200, *,
                 expand: bool = True):
        if int(n_intervals) != n_intervals or n_intervals < 2:
            raise ValueError(f"n_intervals must be an integer >= 2, got {n_intervals!r}")
        self.params = params if params is not None else PendulumParams()
        self.n_intervals = K = int(n_intervals)
        self.dynamics = ChainDynamics(self.params)
        n = self.n_state = self.params.n_state
        f = self.dynamics.casadi_function

        tf = ca.MX.sym("tf")
        mesh = self._mesh = HermiteSimpsonMesh(n, K)
        h = tf / K
        F = f.map(K + 1)(mesh.X, mesh.U)
        Fm = f.map(K)(mesh.Xm, mesh.Um)
        simpson_defect, mid_defect = mesh.defects(F, Fm, h)
        cost = mesh.effort(h)
        w = mesh.w
        g = ca.vertcat(ca.vec(simpson_defect), ca.vec(mid_defect))
        self._n_simpson = n * K
        nlp = {"x": w, "p": tf, "f": cost, "g": g}
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                "ipopt.tol": 1e-10, "ipopt.constr_viol_tol": 1e-10,
                "ipopt.max_iter": 500, "expand": bool(expand)}
        self._solver = ca.nlpsol("hermite_simpson", "ipopt", nlp, opts)
        self._n_decisions = w.shape[0]

    def _bounds(self, winding):
        """Boundary conditions as bounds on the first and last node: hanging, and upright
        in the given winding."""
        lbw = np.full(self._n_decisions, -np.inf)
        ubw = np.full(self._n_decisions, np.inf)
        mesh, K = self._mesh, self.n_intervals
        start, end = self.dynamics.hanging_state, end_state(self.params.n_links, winding)
        lbw[mesh.node_state_slice(0)] = ubw[mesh.node_state_slice(0)] = start
        lbw[mesh.node_state_slice(K)] = ubw[mesh.node_state_slice(K)] = end
        return lbw, ubw

    def solve(self, tf, guess: Trajectory | None = None, start: str | None = None,
              winding=None, cart_limit: float | None = None) -> Trajectory:
        """Solve the NLP for swing-up time ``tf`` (s) from a guess trajectory.

        Parameters
        ----------
        tf : float
            Swing-up time (s).
        guess : Trajectory, optional
            Initial guess (stretched in time to ``tf``); default: links rising
            as pi (1 - cos(pi t / tf)) / 2, cart at rest, u = 0.
        start : str, optional
            Label stored in ``extra["start"]``.
        winding : sequence of odd int, optional
            The end state th_i(t_f) = pi w_i (:mod:`controllers.optimal.winding`);
            default the winding the guess ends in, or (1, ..., 1) without one.
        cart_limit : float, optional
            A bound (m) on ``|x|`` of the cart at every node and midpoint; default none,
            the minimum-effort problem of the paper. Where the bound is active the costate
            from the multipliers is not the unconstrained problem's.

        Returns
        -------
        Trajectory
            ``method="direct"``, sampled at nodes and midpoints (2K+1 samples);
            costate from the defect multipliers, interpolated from the
            midpoints (end values extrapolated); ``extra["winding"]``, and
            ``settings["cart_limit"]`` when a bound was given.

        Raises
        ------
        SolverDidNotConverge
            If IPOPT does not report success.
        """
        tf = check_tf(tf)
        n, K = self.n_state, self.n_intervals
        n_links = self.params.n_links
        if winding is None:
            winding = (winding_of(guess.x[-1], n_links) if guess is not None
                       else paper_winding(n_links))
        winding = check_winding(winding, n_links)
        lbw, ubw = self._bounds(winding)
        if cart_limit is not None:
            cart_limit = float(cart_limit)
            if not (np.isfinite(cart_limit) and cart_limit > 0):
                raise ValueError(f"cart_limit must be a positive number of metres, got "
                                 f"{cart_limit!r}")
            rows = self._mesh.node_rows(0)
            lbw[rows] = np.maximum(lbw[rows], -cart_limit)
            ubw[rows] = np.minimum(ubw[rows], cart_limit)
        t_nodes = np.linspace(0.0, tf, K + 1)
        t_mid = 0.5 * (t_nodes[:-1] + t_nodes[1:])
        nq = n // 2
        if guess is None:
            def guess_xu(tt):
                w = np.pi / tf
                x = np.zeros((n, tt.size))
                ends = np.pi * np.asarray(winding, float)[:, None]
                x[1:nq] = 0.5 * ends * (1 - np.cos(w * tt))
                x[nq + 1:] = 0.5 * ends * w * np.sin(w * tt)
                return x, np.zeros(tt.size)
            label = start or "generic"
        else:
            if guess.params != self.params:
                raise ValueError("guess was solved for another model")
            s = tf / guess.tf

            def guess_xu(tt):
                x = guess.state(tt / s).T
                x[nq:] /= s
                return x, guess.control(tt / s) / s ** 2
            label = start or guess.method
        X0, U0 = guess_xu(t_nodes)
        Xm0, Um0 = guess_xu(t_mid)
        t0 = time.perf_counter()
        w0 = self._mesh.pack(X0, U0, Xm0, Um0)
        if cart_limit is not None:  # a guess past the bound starts on it
            w0 = np.clip(w0, lbw, ubw)
        sol = self._solver(x0=w0, p=tf, lbx=lbw, ubx=ubw, lbg=0.0, ubg=0.0)
        stats = self._solver.stats()
        seconds = time.perf_counter() - t0
        w = np.asarray(sol["x"]).ravel()
        g = np.asarray(sol["g"]).ravel()
        viol = float(np.max(np.abs(g)))
        if not stats["success"]:
            raise SolverDidNotConverge("direct", tf, viol, K + 1, stats["return_status"])
        X, U, Xm, Um = self._mesh.unpack(w)
        nu = np.asarray(sol["lam_g"]).ravel()[:self._n_simpson].reshape(K, n).T
        # The Simpson defects are in state units (not divided by h), so their multipliers
        # are the costate at the interval midpoints without rescaling; the sign is
        # IPOPT's (Lagrangian J + nu'g, see the module docstring).
        lam_mid = -nu
        t_all, x_all, u_all = HermiteSimpsonMesh.interleave(t_nodes, X, U, Xm, Um)
        lam_all = np.empty((n, 2 * K + 1))
        lam_all[:, 1::2] = lam_mid
        lam_all[:, 2:-1:2] = 0.5 * (lam_mid[:, :-1] + lam_mid[:, 1:])
        lam_all[:, 0] = 1.5 * lam_mid[:, 0] - 0.5 * lam_mid[:, 1]
        lam_all[:, -1] = 1.5 * lam_mid[:, -1] - 0.5 * lam_mid[:, -2]
        cost = float(sol["f"])
        settings = {"n_intervals": K, "ipopt_iterations": int(stats["iter_count"]),
                    "ipopt_status": stats["return_status"], "solve_seconds": seconds}
        if cart_limit is not None:
            settings["cart_limit"] = cart_limit
        return Trajectory(t=t_all, x=x_all, u=u_all, costate=lam_all.T, params=self.params,
                          tf=tf, cost=cost, max_residual=viol, method="direct",
                          settings=settings, extra={"start": label, "winding": list(winding)})


@lru_cache(maxsize=8)
def _collocation(params: PendulumParams, n_intervals: int) -> DirectCollocation:
    return DirectCollocation(params, n_intervals)


def solve_direct(tf, params: PendulumParams | None = None, *, guess: Trajectory | None = None,
                 n_intervals: int = 200, start: str | None = None,
                 winding=None, cart_limit: float | None = None) -> Trajectory:
    """Hermite-Simpson collocation of the swing-up (cached NLP per model and mesh size).

    Parameters
    ----------
    tf : float
        Swing-up time (s).
    params : PendulumParams, optional
        The model; default ``guess.params`` or the paper's DIP.
    guess : Trajectory, optional
        Initial guess (e.g. the inversion-based trajectory).
    n_intervals : int
        K, number of collocation intervals (default 200).
    start : str, optional
        Label stored in ``extra["start"]``.
    winding : sequence of odd int, optional
        End state th_i(t_f) = pi w_i; default the guess's, or (1, ..., 1).
    cart_limit : float, optional
        Bound (m) on the cart's ``|x|``; default none.

    Returns
    -------
    Trajectory
        See :meth:`DirectCollocation.solve`. ``cost`` is the NLP's Simpson
        quadrature of the collocated control, exact to O(h^4).
    """
    if params is None:
        params = guess.params if guess is not None else PendulumParams()
    return _collocation(params, int(n_intervals)).solve(tf, guess, start, winding, cart_limit)


def held_on_track(reference: Trajectory, cart_limit: float, *, n_intervals: int = 200
                  ) -> Trajectory:
    """``reference``, or where its cart goes past ``cart_limit`` the minimum-effort swing-up
    of the same t_f and winding that keeps it within.

    The minimum-effort problem has no track: its extremal may pass the end of the track by
    millimetres or leave it. A tracking controller then has no room for its error there,
    and every trial whose cart is a little ahead of the reference leaves the track. This
    solves the same problem with ``|x| <= cart_limit`` on the cart (the direct NLP,
    :meth:`DirectCollocation.solve`, seeded by ``reference``): the constrained local optimum
    IPOPT reaches from the extremal. That may also be another extremal of the winding, which
    never touches the bound and costs less than ``reference`` (the long DIP of
    ``benchmarks/pendulums/`` at 2.2 s: 66.58 against 73.73 N^2 s).

    Parameters
    ----------
    reference : Trajectory
        A swing-up (an extremal of :func:`controllers.optimal.swingup.solve`).
    cart_limit : float
        Bound (m) on the cart's ``|x|``.
    n_intervals : int
        K of the direct NLP (default 200, the direct cross-check's).

    Returns
    -------
    Trajectory
        ``reference`` itself when its cart stays within ``cart_limit``; else the constrained
        optimum (``method="direct"``) with ``extra["held_on_track"]``: the bound
        (``cart_limit``, m) and the extremal's ``cost`` (N^2 s), ``reach`` (its largest
        ``|x|``, m) and ``method``.

    Raises
    ------
    SolverDidNotConverge
        If the constrained NLP does not converge (no swing-up of that t_f and winding keeps
        within the bound, or IPOPT did not find one).
    """
    reach = float(np.abs(np.asarray(reference.x)[:, 0]).max())
    if reach <= cart_limit:
        return reference
    held = solve_direct(reference.tf, reference.params, guess=reference, n_intervals=n_intervals,
                        start="held on track", winding=reference.extra.get("winding"),
                        cart_limit=cart_limit)
    return replace(held, extra={**held.extra, "held_on_track": {
        "cart_limit": float(cart_limit), "cost": float(reference.cost), "reach": reach,
        "method": reference.method}})
