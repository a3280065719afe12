"""The swing-up pipeline: inversion-based guess, direct start, indirect refinement, best extremal.

:func:`solve` runs several starts for one swing-up time and returns the
indirect (Pontryagin) extremal of lowest effort; :func:`sweep` does so over a
range of times, each time adding the previous time's optimum as a
continuation start.

Why the direct method sits, by default, between a guess and the indirect solve:
the TPBVP is violently unstable (the costate equations run the linearised
dynamics backwards). A coarse Hermite-Simpson solution (100 intervals by
default) started from any guess gives states and, through its defect
multipliers, costates close enough for every indirect solver. scipy's
``solve_bvp`` needs it: from the inversion trajectory with least-squares
costates (:func:`controllers.indirect.fit_costate`) it does not converge at
t_f = 2.2 s. The package's Gauss-Legendre collocation solver (the default)
does converge from there, to the same extremal, so ``direct_seed=False``
skips the direct step for the inversion start (the fast path below) and
falls back to it if the indirect solve fails.

Starts (each: guess -> direct with ``coarse_intervals``; the best distinct
direct optima -> indirect):

``"inversion"``
    Graichen's inversion-based trajectory (the paper's start).
``"monotone"``, ``"preswing"``, ``"counterswing"``
    Smooth shape guesses, see :func:`shape_guess`.
``"delayed"``
    For t_f > ``DELAY_FROM_TF`` (2.5 s): the optimum for 2.5 s (solved with the
    other starts), started late by t_f - 2.5 s (:func:`delayed`). Waiting while
    hanging is free, so J*(t_f) <= J*(2.5); without this start a standalone
    solve for long times can end on a worse extremal than :func:`sweep` finds.
``"continuation"``
    A given solution for a shorter time, started late (:func:`delayed`: free
    waiting while hanging), or for a longer time, squeezed; used by :func:`sweep`.

``solve(tf)`` with the default starts is the robust call; the fast path (what
``benchmarks/bench_solver.py`` times) is ``solve(tf, starts=("inversion",),
direct_seed=False)``: the paper's start only, straight into the indirect
solver, which at t_f = 2.2 s reaches the same extremal.
"""

from __future__ import annotations

import time

import numpy as np

from dip_env.model import PendulumParams

from ._bvp import SolverDidNotConverge, check_tf
from .direct import solve_direct
from .indirect import solve_indirect
from .inversion import link_rise, solve_inversion
from .trajectory import Trajectory

__all__ = ["solve", "sweep", "shape_guess", "delayed", "SHAPE_STARTS", "DEFAULT_STARTS",
           "SWEEP_STARTS", "DELAY_FROM_TF"]

#: Shape guesses: the offset added to every link's monotone rise, per link.
SHAPE_STARTS = ("monotone", "preswing", "counterswing")
#: Starts tried by :func:`solve` by default, in order.
DEFAULT_STARTS = ("inversion",) + SHAPE_STARTS + ("delayed",)
#: Starts of :func:`sweep`: its continuation from the previous optimum replaces "delayed".
SWEEP_STARTS = ("inversion",) + SHAPE_STARTS
#: The swing-up time (s) the ``"delayed"`` start solves first and then starts late.
DELAY_FROM_TF = 2.5


def shape_guess(tf: float, params: PendulumParams, kind: str = "monotone",
                n_nodes: int = 81) -> Trajectory:
    """A smooth, model-independent guess trajectory (cart at rest, u = 0), with the link
    angles of :func:`controllers.inversion.link_rise` of the given ``kind``.

    Returns
    -------
    Trajectory
        ``method="guess"``, with analytic state derivatives.
    """
    if kind not in SHAPE_STARTS:
        raise ValueError(f"kind must be one of {SHAPE_STARTS}, got {kind!r}")
    t = np.linspace(0.0, tf, n_nodes)
    th, thd, thdd = link_rise(t, tf, params.n_links, kind)
    zeros = np.zeros((1, t.size))
    x = np.vstack([zeros, th, zeros, thd])
    x_dot = np.vstack([zeros, thd, zeros, thdd])
    return Trajectory(t=t, x=x.T, u=np.zeros(t.size), x_dot=x_dot.T, params=params, tf=tf,
                      cost=0.0, max_residual=float("nan"), method="guess",
                      extra={"shape": kind})


def delayed(trajectory: Trajectory, tf: float) -> Trajectory:
    """A swing-up of time ``trajectory.tf`` started late so that it ends at ``tf``.

    Waiting hanging at rest costs nothing (u = 0 holds the equilibrium), so the
    result is feasible for swing-up time ``tf`` with the same effort: a
    continuation start that makes J*(t_f) found by :func:`sweep` non-increasing.
    """
    delay = tf - trajectory.tf
    if delay < 0:
        raise ValueError(f"cannot delay a {trajectory.tf:g} s swing-up to end at {tf:g} s")
    if delay == 0:
        return trajectory
    n_wait = max(2, int(np.ceil(delay / trajectory.tf * trajectory.t.size)))
    t_wait = np.linspace(0.0, delay, n_wait)[:-1]
    rest = np.zeros((t_wait.size, trajectory.x.shape[1]))
    return Trajectory(t=np.concatenate([t_wait, trajectory.t + delay]),
                      x=np.vstack([rest, trajectory.x]),
                      u=np.concatenate([np.zeros(t_wait.size), trajectory.u]),
                      x_dot=np.vstack([rest, trajectory.x_dot]), params=trajectory.params,
                      tf=tf, cost=trajectory.cost, max_residual=float("nan"), method="guess",
                      extra={"delayed_from": trajectory.tf})


class _NotApplicable(Exception):
    """A start that does not apply to this swing-up time."""


def _guess_for(tf, params, start, seed, solve_kwargs):
    """The guess trajectory of one start, and the inversion-based trajectory if it is one."""
    if start == "delayed":
        if tf <= DELAY_FROM_TF:
            raise _NotApplicable(f"only for tf > {DELAY_FROM_TF:g} s")
        short = solve(DELAY_FROM_TF, params, starts=[s for s in DEFAULT_STARTS if s != "delayed"],
                      **solve_kwargs)
        return delayed(short, tf), None
    if start == "inversion":
        inversion = solve_inversion(tf, params)
        return inversion, inversion
    if start in SHAPE_STARTS:
        return shape_guess(tf, params, start), None
    if start == "continuation":
        if seed is None:
            raise ValueError("the 'continuation' start needs a seed trajectory")
        return delayed(seed, tf) if tf >= seed.tf else seed, None
    raise ValueError(f"unknown start {start!r}; known: {DEFAULT_STARTS + ('continuation',)}")


def solve(tf: float, params: PendulumParams | None = None, *, starts=DEFAULT_STARTS,
          seed: Trajectory | None = None, coarse_intervals: int = 100,
          refine_intervals: int = 200, tol: float = 1e-6, max_nodes: int = 5000,
          direct_seed: bool = True) -> Trajectory:
    """The minimum-effort swing-up for time ``tf``: best indirect extremal over several starts.

    Every start's guess is first solved by the direct method on
    ``coarse_intervals`` intervals (robust, cheap); the distinct direct optima
    are then refined by the indirect solver in order of increasing effort,
    and the first that converges is returned (so the result is the lowest-J
    extremal found). A direct optimum whose indirect refinement fails is
    re-solved on ``refine_intervals`` intervals and refined again.

    With ``direct_seed=False`` the indirect solver first starts from every
    guess itself, with least-squares costates
    (:func:`controllers.indirect.fit_costate`); only the starts for which that
    fails go through the direct method as above, and the lowest-J extremal of
    all is returned. That suits guesses with a realistic control (the
    inversion-based one; the shape guesses have u = 0, hence zero costates):
    ``solve(tf, starts=("inversion",), direct_seed=False)`` is the fast path.

    Parameters
    ----------
    tf : float
        Swing-up time (s).
    params : PendulumParams, optional
        The model (default: the paper's DIP).
    starts : sequence of str
        Which starts to run (see the module docstring); ``"continuation"`` is
        added automatically when ``seed`` is given. The default runs all of
        them (robust; for t_f > 2.5 s it includes a solve at 2.5 s for the
        ``"delayed"`` start); ``("inversion",)`` is the fast path.
    seed : Trajectory, optional
        A solution for a nearby t_f to continue from.
    coarse_intervals, refine_intervals : int
        Intervals of the direct solves.
    tol : float
        Tolerance of the indirect solve (relative RMS residual of every interval).
    max_nodes : int
        Indirect mesh limit per attempt.
    direct_seed : bool
        Seed the indirect solver with direct solutions (default), or first try
        it from the guesses themselves (see above).

    Returns
    -------
    Trajectory
        ``method="indirect"``; ``extra["start"]`` names the winning start,
        ``extra["starts"]`` maps every start to its direct J (or failure),
        ``extra["inversion"]`` holds the inversion-based trajectory's summary
        when that start ran; ``settings["solve_seconds"]`` is the wall time of
        the whole pipeline.

    Raises
    ------
    SolverDidNotConverge
        If no start converged.
    """
    tf = check_tf(tf)
    params = params if params is not None else PendulumParams()
    starts = list(starts)
    known = DEFAULT_STARTS + ("continuation",)
    unknown = [s for s in starts if s not in known]
    if unknown:
        raise ValueError(f"unknown starts {unknown}; known: {known}")
    solve_kwargs = dict(coarse_intervals=coarse_intervals, refine_intervals=refine_intervals,
                        tol=tol, max_nodes=max_nodes)
    if seed is not None and "continuation" not in starts:
        starts.append("continuation")
    if not starts:
        raise ValueError("starts must name at least one start")
    t0 = time.perf_counter()
    outcomes, candidates, inversion, last_error = {}, [], None, None
    extremals = []  # indirect solutions started from the guesses (direct_seed=False)
    for start in starts:
        from_guess = None
        try:
            guess, inv = _guess_for(tf, params, start, seed, solve_kwargs)
            inversion = inv if inv is not None else inversion
            if not direct_seed:
                try:
                    extremals.append(solve_indirect(guess, tol=tol, max_nodes=max_nodes,
                                                    start=start))
                    outcomes[start] = {"indirect": "converged from the guess "
                                                   "(least-squares costates)"}
                    continue
                except SolverDidNotConverge as exc:
                    from_guess = f"failed ({exc.solver_message})"
                    last_error = exc
            direct = solve_direct(tf, params, guess=guess, n_intervals=coarse_intervals,
                                  start=start)
        except _NotApplicable as exc:
            outcomes[start] = f"skipped: {exc}"
            continue
        except SolverDidNotConverge as exc:
            outcomes[start] = f"failed: {exc.method} solver ({exc.solver_message})"
            last_error = exc
            continue
        outcomes[start] = {"J_direct": direct.cost}
        if from_guess is not None:
            outcomes[start]["indirect_from_guess"] = from_guess
        candidates.append(direct)
    # Starts reaching the same direct optimum count as one; the first in start order
    # keeps it, the others are listed as reaching it too.
    distinct = []
    for cand in candidates:
        twin = next((d for d in distinct if abs(cand.cost - d.cost) <= 1e-6 * d.cost), None)
        if twin is None:
            distinct.append(cand)
        else:
            outcomes[twin.extra["start"]].setdefault("same_optimum_as", []).append(
                cand.extra["start"])
            outcomes[cand.extra["start"]]["same_optimum_as"] = [twin.extra["start"]]
    distinct.sort(key=lambda tr: tr.cost)
    best = None
    for cand in distinct:
        start = cand.extra["start"]
        for attempt in ("coarse", "refined"):
            try:
                if attempt == "refined":
                    cand = solve_direct(tf, params, guess=cand, n_intervals=refine_intervals,
                                        start=start)
                best = solve_indirect(cand, tol=tol, max_nodes=max_nodes, start=start)
                outcomes[start]["indirect"] = f"converged from the {attempt} direct solution"
                break
            except SolverDidNotConverge as exc:
                outcomes[start]["indirect"] = f"failed ({exc.solver_message})"
                last_error = exc
        if best is not None:
            break
    if extremals:
        best = min(extremals + ([best] if best is not None else []), key=lambda tr: tr.cost)
    if best is None:
        resid = last_error.max_residual if last_error is not None else float("nan")
        mesh = last_error.mesh_size if last_error is not None else 0
        raise SolverDidNotConverge("swing-up pipeline", tf, resid, mesh,
                                   "no start converged: " + "; ".join(
                                       f"{k}: {v}" for k, v in outcomes.items()))
    best.settings["solve_seconds"] = time.perf_counter() - t0
    best.settings["starts"] = starts
    best.settings["coarse_intervals"] = coarse_intervals
    best.settings["refine_intervals"] = refine_intervals
    best.settings["direct_seed"] = direct_seed
    best.extra["starts"] = outcomes
    if inversion is not None:
        best.extra["inversion"] = {"p_inversion": inversion.extra["p_inversion"],
                                   "cost": inversion.cost, "cart_range": inversion.cart_range,
                                   "max_force": inversion.max_force,
                                   "start": inversion.settings["start"]}
        best.extra["p_inversion"] = inversion.extra["p_inversion"]
    return best


def sweep(tfs, params: PendulumParams | None = None, *, starts=SWEEP_STARTS,
          progress=None, **kwargs) -> list[Trajectory]:
    """J*(t_f): :func:`solve` for each time, continuing from the previous optimum.

    Parameters
    ----------
    tfs : sequence of float
        Swing-up times (s), solved in the given order.
    params : PendulumParams, optional
    starts : sequence of str
        Passed to :func:`solve`.
    progress : callable, optional
        Called as ``progress(tf, trajectory_or_exception)`` after each time.
    **kwargs
        Passed to :func:`solve`.

    Returns
    -------
    list of Trajectory or SolverDidNotConverge
        One entry per time: the optimum, or the exception if none converged.
    """
    tfs = [check_tf(tf) for tf in tfs]
    if not tfs:
        raise ValueError("tfs must contain at least one swing-up time")
    out, seed = [], None
    for tf in tfs:
        try:
            best = solve(tf, params, starts=starts, seed=seed, **kwargs)
            seed = best
        except SolverDidNotConverge as exc:
            best = exc
        out.append(best)
        if progress is not None:
            progress(tf, best)
    return out


def report(tf: float, params: PendulumParams | None = None, *, starts=DEFAULT_STARTS,
           direct_intervals: int = 200, **kwargs):
    """Solve, cross-check and summarise one swing-up time (what ``dip-swingup solve`` prints).

    Parameters
    ----------
    tf : float
        Swing-up time (s).
    params : PendulumParams, optional
    starts : sequence of str
        Passed to :func:`solve`.
    direct_intervals : int
        Intervals of the direct cross-check (started from the optimum).
    **kwargs
        Passed to :func:`solve`.

    Returns
    -------
    summary : dict
        JSON-serialisable: tf, p_inversion, J_inversion, J_optimal, J_direct,
        cart ranges (m), peak forces (N), max_residual, solve_seconds, method,
        start, starts.
    optimum, inversion, direct : Trajectory
    """
    params = params if params is not None else PendulumParams()
    optimum = solve(tf, params, starts=starts, **kwargs)
    inversion = solve_inversion(tf, params)
    direct = solve_direct(tf, params, guess=optimum, n_intervals=direct_intervals,
                          start="optimum")
    summary = {
        "tf": optimum.tf,
        "p_inversion": list(inversion.extra["p_inversion"]),
        "J_inversion": inversion.cost,
        "J_optimal": optimum.cost,
        "J_direct": direct.cost,
        "direct_intervals": direct_intervals,
        "cart_range_inversion": inversion.cart_range,
        "cart_range_optimal": optimum.cart_range,
        "max_force_inversion": inversion.max_force,
        "max_force_optimal": optimum.max_force,
        "max_residual": optimum.max_residual,
        "solve_seconds": optimum.settings["solve_seconds"],
        "method": optimum.method,
        "start": optimum.extra["start"],
        "starts": optimum.extra["starts"],
        "mesh_nodes": optimum.settings["mesh_nodes"],
    }
    return summary, optimum, inversion, direct
