"""The swing-up pipeline: windings, stored or cold starts, indirect refinement, best extremal.

:func:`solve` returns, for one swing-up time, the indirect (Pontryagin) extremal of lowest
effort over the windings of the upright end state (:mod:`controllers.optimal.winding`;
``winding="best"`` by default, or one pinned) and over several starts; :func:`sweep` does so
over a range of times, each winding continuing from its previous optimum.

The swing-up has many local minima, so which extremal a start reaches decides the answer.
For the shipped pendulum the ``"library"`` start comes first: extremals stored for a grid of
t_f (:mod:`controllers.optimal.library`, found offline by a multi-start search and
continuation, each checked to be a minimum), rescaled to the asked t_f and refined by the
indirect solver in tens of milliseconds. Its result is accepted when it costs no more than
the cheapest stored extremal of any shorter time (waiting while hanging is free, so that
one, started late, is feasible: the returned J* cannot rise with t_f); then the cold starts
do not run. For another model, or when the library start fails, the cold starts run; a model
with no library of its own first gets the ``"transfer"`` start, the nearest shipped
pendulum's extremals carried over to it.

Why the direct method sits, by default, between a cold guess and the indirect solve: the
TPBVP is violently unstable (the costate equations run the linearised dynamics backwards). A
coarse Hermite-Simpson solution (100 intervals by default) started from any guess gives
states and, through its defect multipliers, costates close enough for every indirect solver.
scipy's ``solve_bvp`` needs it: from the inversion trajectory with least-squares costates
(:func:`controllers.optimal.indirect.fit_costate`) it does not converge at t_f = 2.2 s. The
package's Gauss-Legendre collocation solver (the default) does converge from there, to the
same extremal, so ``direct_seed=False`` skips the direct step for the inversion start (the
fast path below) and falls back to it if the indirect solve fails.

Starts (cold ones: guess -> direct with ``coarse_intervals``; the best
distinct direct optima -> indirect):

``"library"``
    The stored extremals nearest t_f (see above); skipped for another model.
``"transfer"``
    For a model with no library of its own: the stored extremals of the nearest shipped
    pendulum with as many links, at nearby times in its own time scale, carried over
    (:mod:`controllers.optimal.transfer`: time, cart path and force scaled) and refined by
    the indirect solver; every one that converges is a candidate.
``"inversion"``
    Graichen's inversion-based trajectory (the paper's start).
``"monotone"``, ``"preswing"``, ``"counterswing"``
    Smooth shape guesses, see :func:`controllers.optimal.guesses.shape_guess`.
``"delayed"``
    For t_f > :attr:`SwingupSettings.delay_from_tf` (2.5 s for the DIP, scaled by the time
    scale for another pendulum): the optimum for that time (solved with the other cold
    starts), started late (:func:`~controllers.optimal.guesses.delayed`). Waiting while
    hanging is free, so J*(t_f) <= J*(delay_from_tf).
``"continuation"``
    A given solution for a shorter time, started late (waiting while hanging is free), or
    for a longer time, squeezed; used by :func:`sweep`.
``"descent"``
    Last, from each winding's cheapest extremal: the direct NLP seeded by it, refined by the
    indirect solver, kept if cheaper (:mod:`controllers.optimal.descent`: an extremal may be
    a saddle of the effort).

``solve(tf)`` is the robust call; the paper's fast path (what ``benchmarks/bench_solver.py``
times as (a)) is ``solve(tf, winding=(1, 1), starts=("inversion",), direct_seed=False)``:
the paper's end state and start only, straight into the indirect solver (74.1595 N^2 s at
t_f = 2.2 s, the extremal the paper reports; the library holds a cheaper one for that end
state).

The pipeline's tuned numbers (the delayed start's time, the library start's mesh, Newton
iterations and fallback) are a :class:`SwingupSettings`, loaded per pendulum from
``controllers/tuned/<pendulum>/swingup.yaml`` (:mod:`controllers.tuning`).

Bounds: a ``time_limit`` (:data:`DEFAULT_TIME_LIMIT`) is checked between windings, starts
and meshes; a solve under way finishes (a direct one stops after 500 IPOPT iterations, an
indirect one after 7 meshes of 30 Newton iterations). Beyond a shipped library's longest t_f,
the cheapest stored extremal of a shorter time started late (``ExtremalLibrary.bound``) is
refined on a horizon of at most :data:`BEYOND_REFINE_FACTOR` times that t_f and kept if
cheaper; no cold start runs. For a model without a library of its own, beyond
:attr:`SwingupSettings.longest_cold_tf` (the DIP's library range, 6 s, in the pendulum's time
scale), the starts (with ``"library"`` and ``"delayed"`` among them, as by default) run at the
delayed start's time and at that longest one, and the cheaper optimum is started late.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import replace

import numpy as np

from dip_env.model import PendulumParams

from controllers.errors import SolverDidNotConverge
from controllers.optimal._budget import (SolveBudget, checked_jobs, failure_line,
                                        windings_in_processes)
from controllers.optimal._bvp import check_tf
from controllers.optimal.descent import DESCENT, descend
from controllers.optimal.direct import solve_direct
from controllers.optimal.indirect import solve_indirect
from controllers.optimal.guesses import SHAPE_STARTS, delayed, shape_guess
from controllers.optimal.inversion import solve_inversion
from controllers.optimal.library import library_for, refine_intervals
from controllers.optimal.swingup_settings import SwingupSettings
from controllers.optimal.trajectory import Trajectory
from controllers.optimal.transfer import transfer_start
from controllers.optimal.winding import (canonical, canonical_windings, check_winding,
                                         format_winding, mirrored, paper_winding, parse_winding)

__all__ = ["solve", "solve_windings", "sweep", "report",
           "windings_to_solve", "COLD_STARTS", "DEFAULT_STARTS", "SWEEP_STARTS",
           "KNOWN_STARTS", "DESCENT", "SwingupSettings", "library_intervals",
           "DEFAULT_TIME_LIMIT", "BEYOND_REFINE_FACTOR"]

#: The starts that need no library: the paper's, the shape guesses, a delayed shorter solution.
COLD_STARTS = ("inversion",) + SHAPE_STARTS + ("delayed",)
#: Starts tried by :func:`solve` by default, in order.
DEFAULT_STARTS = ("library", "transfer") + COLD_STARTS + (DESCENT,)
#: Starts of :func:`sweep`: its continuation from the previous optimum replaces "delayed".
SWEEP_STARTS = ("library", "transfer", "inversion") + SHAPE_STARTS
#: Relative slack of the bound check (the cheapest stored extremal of a shorter time): the
#: same extremal re-solved to the tolerance differs from the stored J far below this.
BOUND_SLACK = 1e-7
#: Every start :func:`solve` knows.
KNOWN_STARTS = DEFAULT_STARTS + ("continuation",)
#: Default time budget of :func:`solve` (s); measured solve times in docs/guide/solving.md.
DEFAULT_TIME_LIMIT = 300.0
#: Beyond a shipped library's longest t_f, the refinement's longest horizon in units of that
#: t_f (its direct mesh has 80 intervals per second: 2 s at 8 s, 30 s at 12 s for the DIP).
BEYOND_REFINE_FACTOR = 1.5


class _NotApplicable(Exception):
    """A start that does not apply to this swing-up time."""


def _guess_for(tf, params, start, seed, winding, solve_kwargs):
    """The guess trajectory of one cold start, and the inversion-based trajectory if it is one."""
    if start == "delayed":
        delay_from = solve_kwargs["settings"].delay_from_tf
        if tf <= delay_from:
            raise _NotApplicable(f"only for tf > {delay_from:g} s")
        short = _solve_winding(delay_from, params, winding,
                               [s for s in COLD_STARTS if s != "delayed"], None, **solve_kwargs)
        return delayed(short, tf), None
    if start == "inversion":
        inversion = solve_inversion(tf, params, winding=winding)
        return inversion, inversion
    if start in SHAPE_STARTS:
        return shape_guess(tf, params, start, winding=winding), None
    if start == "continuation":
        if seed is None:
            raise _NotApplicable(f"no seed trajectory with winding {format_winding(winding)}")
        return delayed(seed, tf) if tf >= seed.tf else seed, None
    raise ValueError(f"unknown start {start!r}; known: {KNOWN_STARTS}")


def _library_for(params, use_library):
    if not use_library:
        return None
    lib = library_for(params) if use_library is True else use_library
    return lib if lib is not None and lib.applies_to(params) else None


def _from_library(tf, lib, winding, tol, max_nodes, outcomes, settings):
    """The "library" start: the stored extremals of ``winding`` nearest ``tf`` (the nearer
    first, the other if that fails), rescaled in time and refined by the indirect solver. If
    none converges to at most the cheapest stored extremal of a shorter time (feasible here
    after a wait), the nearest one rescaled and that one started late go through the direct
    method first.

    Returns the best extremal found or None; ``outcomes`` gets the diagnostics.
    """
    bound, bound_index = lib.bound(tf, winding)
    found, notes = [], []
    neighbours = lib.neighbours(tf, winding)
    for i in neighbours:
        try:
            found.append(solve_indirect(lib.trajectory(i), tf=tf, tol=tol, max_nodes=max_nodes,
                                        n_intervals=library_intervals(tf, settings),
                                        max_iter=settings.library_newton_iterations,
                                        start="library",
                                        winding=winding))
            notes.append(f"from t_f = {lib.tf[i]:g}: J = {found[-1].cost:.6g}")
            if found[-1].cost <= bound * (1 + BOUND_SLACK):
                break
        except SolverDidNotConverge as exc:
            notes.append(f"from t_f = {lib.tf[i]:g}: failed ({exc.solver_message})")
    if not found or min(tr.cost for tr in found) > bound * (1 + BOUND_SLACK):
        seeds = [lib.trajectory(i) for i in neighbours[:1]]
        if bound_index is not None and lib.tf[bound_index] < tf - 1e-12:
            seeds.append(delayed(lib.trajectory(bound_index), tf))
        for guess in seeds:
            label = (f"t_f = {guess.extra['delayed_from']:g} started late" if "delayed_from"
                     in guess.extra else f"t_f = {guess.tf:g} rescaled")
            # The direct method converges from where the indirect solver does not; its
            # 200-interval solution is close enough for the indirect solver at every t_f
            # of the library, and a finer mesh is the last resort.
            for n_intervals in sorted({settings.direct_fallback_intervals,
                                       refine_intervals(tf)}):
                try:
                    direct = solve_direct(tf, lib.params, guess=guess, n_intervals=n_intervals,
                                          start="library", winding=winding)
                    found.append(solve_indirect(direct, tol=tol, max_nodes=max_nodes,
                                                n_intervals=library_intervals(tf, settings),
                                                start="library", winding=winding))
                    notes.append(f"direct ({n_intervals} intervals) from {label}: "
                                 f"J = {found[-1].cost:.6g}")
                    break
                except SolverDidNotConverge as exc:
                    notes.append(f"direct ({n_intervals} intervals) from {label}: failed "
                                 f"({exc.solver_message})")
            if found and min(tr.cost for tr in found) <= bound * (1 + BOUND_SLACK):
                break
    outcomes["library"] = {"bound": bound if bound_index is not None else None,
                           "attempts": notes}
    if not found:
        return None
    best = min(found, key=lambda tr: tr.cost)
    outcomes["library"]["J_indirect"] = best.cost
    return best


def _beyond_library(tf, lib, winding, tol, max_nodes, outcomes, settings, budget):
    """The "library" start beyond the library's longest t_f (module docstring), never None: the
    stored extremal started late, or its refinement from there and (on the whole horizon or
    if that failed) from the nearest one rescaled, whichever is cheapest."""
    longest, (bound, index) = float(lib.tf.max()), lib.bound(tf, winding)
    stored, horizon = lib.trajectory(index), min(tf, BEYOND_REFINE_FACTOR * longest)
    notes, answer = [f"t_f = {stored.tf:g} started late: J = {bound:.6g}"], stored
    for how in ("started late", "rescaled"):
        if how == "rescaled" and horizon < tf and answer is not stored:
            break  # a floor far beyond the library: one refinement is enough
        if budget.spent(f"the refinement on {horizon:g} s from t_f = {stored.tf:g} {how} "
                        f"(winding {format_winding(winding)})"):
            notes.append(f"refinement from t_f = {stored.tf:g} {how} not run: time limit")
            break
        budget.step(f"library refinement on {horizon:g} s ({how})", start=False)
        if how == "rescaled":
            rescaled = {}
            found = _from_library(horizon, lib, winding, tol, max_nodes, rescaled, settings)
            notes += rescaled["library"]["attempts"]
        else:
            k, found = refine_intervals(horizon), None
            label = f"direct ({k} intervals) on {horizon:g} s from t_f = {stored.tf:g} {how}"
            try:
                direct = solve_direct(horizon, lib.params, guess=delayed(stored, horizon),
                                      n_intervals=k, start="library", winding=winding)
                found = solve_indirect(direct, tol=tol, max_nodes=max_nodes, start="library",
                                       n_intervals=library_intervals(horizon, settings),
                                       winding=winding)
                notes.append(f"{label}: J = {found.cost:.6g}")
            except SolverDidNotConverge as exc:
                notes.append(f"{label}: failed ({exc.solver_message})")
        if found is not None and found.cost <= bound * (1 + BOUND_SLACK) and (
                answer is stored or found.cost < answer.cost):
            answer = found
    outcomes["library"] = {"bound": bound, "beyond_longest_tf": longest, "attempts": notes,
                           "J_indirect": answer.cost}
    return answer if answer.tf == tf else _started_late(answer, tf)


def _beyond_cold_range(tf, params, winding, starts, solve_kwargs, outcomes):
    """For a model without a library, a t_f beyond ``settings.longest_cold_tf``: over so long
    a horizon the cold starts' direct mesh cannot resolve the swing, so the starts solve at
    the delayed start's time and at the longest cold one (from the first, started late,
    among others), and the cheaper optimum is started late (waiting while hanging is free:
    J*(t_f) is at most either), as beyond a library's range; never None."""
    settings = solve_kwargs["settings"]
    others = [s for s in starts if s != "delayed"]
    shorter = _solve_winding(settings.delay_from_tf, params, winding, others, None,
                             **solve_kwargs)
    found = [shorter]
    try:
        found.append(_solve_winding(settings.longest_cold_tf, params, winding,
                                    others + ["continuation"], shorter, **solve_kwargs))
    except SolverDidNotConverge:
        pass
    best = min(found, key=lambda tr: tr.cost)
    outcomes.update({start: f"run at {', '.join(f'{tr.tf:g}' for tr in found)} s (beyond the "
                            f"longest cold t_f)" for start in others if start != "library"})
    outcomes["delayed"] = {"J_at": {f"{tr.tf:g}": tr.cost for tr in found},
                           "started_late_from": best.tf, "start_there": best.extra["start"]}
    late = _started_late(best, tf)
    late.extra["beyond"] = "the cold starts' range"
    return late


def _started_late(extremal: Trajectory, tf: float) -> Trajectory:
    """:func:`~controllers.optimal.guesses.delayed` keeping the extremal's costates (zero
    while waiting), mesh and residual: ``method="delayed"``, since the costate jumps where
    the swing begins."""
    late, dot = delayed(extremal, tf), extremal.costate_dot
    pad = np.zeros((late.t.size - extremal.t.size, extremal.costate.shape[1]))
    return replace(late, costate=np.vstack([pad, extremal.costate]),
                   costate_dot=None if dot is None else np.vstack([pad, dot]),
                   max_residual=extremal.max_residual, method="delayed",
                   settings=dict(extremal.settings),
                   extra=dict(extremal.extra, delayed_from=extremal.tf))


def library_intervals(tf: float, settings: SwingupSettings | None = None) -> int:
    """Initial uniform intervals of the indirect solve from a stored extremal: about as
    many as its converged mesh has (``settings.library_intervals_per_second`` per second
    of t_f; default :class:`SwingupSettings`' defaults), at least 20.

    A coarser start (the default one per 0.11 s) costs 2-3 times the Newton iterations from a
    guess this close, and mesh refinements on top.
    """
    settings = settings if settings is not None else SwingupSettings()
    return max(20, int(np.ceil(settings.library_intervals_per_second * tf)))


def _solve_winding(tf, params, winding, starts, seed, *, settings, coarse_intervals=100,
                   refine_intervals=200, tol=1e-6, max_nodes=5000, direct_seed=True,
                   library=True, budget):
    """The lowest-effort extremal found for one canonical winding (see :func:`solve`)."""
    solve_kwargs = dict(coarse_intervals=coarse_intervals, refine_intervals=refine_intervals,
                        tol=tol, max_nodes=max_nodes, direct_seed=direct_seed, library=library,
                        settings=settings, budget=budget)
    t0 = time.perf_counter()
    outcomes, candidates, inversion, last_error = {}, [], None, None
    extremals = []  # indirect solutions started from the guesses (direct_seed=False)
    best = None
    lib = _library_for(params, library) if "library" in starts else None
    if "library" in starts:
        if lib is None:
            outcomes["library"] = ("skipped: no library for this model" if library
                                   else "skipped: library=False")
        else:
            beyond = library is True and tf > lib.tf.max() + 1e-12
            budget.step("library (beyond its range)" if beyond else "library")
            if beyond:
                best = _beyond_library(tf, lib, winding, tol, max_nodes, outcomes, settings,
                                       budget)
            else:
                best = _from_library(tf, lib, winding, tol, max_nodes, outcomes, settings)
                bound = outcomes["library"]["bound"]
                if best is not None and bound is not None and best.cost > bound * (1 + BOUND_SLACK):
                    extremals.append(best)
                    budget.found(best.cost)
                    best = None
            if best is not None:
                why = "beyond the library's range" if beyond else "the library start converged"
                for start in starts:
                    if start != "library":
                        outcomes[start] = f"not run: {why}"
                return _finish(best, tf, params, winding, starts, outcomes, None, t0,
                               solve_kwargs)
    longest = settings.longest_cold_tf
    # With the library start asked for (the default solve, not a library build's search).
    if lib is None and {"library", "delayed"} <= set(starts) and tf > longest + 1e-12:
        best = _beyond_cold_range(tf, params, winding, starts, solve_kwargs, outcomes)
        return _finish(best, tf, params, winding, starts, outcomes, None, t0, solve_kwargs)
    for start in starts:
        if start in ("library", DESCENT):
            continue
        if budget.spent(f"start {start} (winding {format_winding(winding)})"):
            outcomes[start] = "not run: time limit"
            continue
        if start == "transfer":
            found = transfer_start(tf, params, winding, tol=tol, max_nodes=max_nodes,
                                   outcomes=outcomes, budget=budget,
                                   own_library=lib, library=library)
            extremals += found
            if found:
                budget.found(min(tr.cost for tr in found))
            continue
        budget.step(start)
        from_guess = None
        try:
            guess, inv = _guess_for(tf, params, start, seed, winding, solve_kwargs)
            inversion = inv if inv is not None else inversion
            if not direct_seed:
                try:
                    extremals.append(solve_indirect(
                        guess, tol=tol, max_nodes=max_nodes, start=start, winding=winding,
                        max_iter=settings.refine_newton_iterations))
                    outcomes[start] = {"indirect": "converged from the guess "
                                                   "(least-squares costates)"}
                    budget.found(extremals[-1].cost)
                    continue
                except SolverDidNotConverge as exc:
                    from_guess = f"failed ({exc.solver_message})"
                    last_error = exc
            direct = solve_direct(tf, params, guess=guess, n_intervals=coarse_intervals,
                                  start=start, winding=winding)
        except _NotApplicable as exc:
            outcomes[start] = f"skipped: {exc}"
            budget.tried -= 1
            continue
        except SolverDidNotConverge as exc:
            outcomes[start] = f"failed: {exc.method} solver ({exc.solver_message})"
            last_error = exc
            continue
        except (np.linalg.LinAlgError, FloatingPointError) as exc:
            outcomes[start] = f"failed: {type(exc).__name__} ({exc})"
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
    for cand in distinct:
        start = cand.extra["start"]
        for attempt in ("coarse", "refined"):
            if budget.spent(f"indirect from the {attempt} {start} start "
                            f"(winding {format_winding(winding)})"):
                outcomes[start]["indirect"] = "not run: time limit"
                break
            budget.step(f"indirect from the {attempt} {start} start", start=False)
            try:
                if attempt == "refined":
                    cand = solve_direct(tf, params, guess=cand, n_intervals=refine_intervals,
                                        start=start, winding=winding)
                best = solve_indirect(cand, tol=tol, max_nodes=max_nodes, start=start,
                                      winding=winding,
                                      max_iter=settings.refine_newton_iterations)
                outcomes[start]["indirect"] = f"converged from the {attempt} direct solution"
                break
            except SolverDidNotConverge as exc:
                outcomes[start]["indirect"] = f"failed ({exc.solver_message})"
                last_error = exc
        if best is not None or budget.not_tried:
            break
    if extremals:
        best = min(extremals + ([best] if best is not None else []), key=lambda tr: tr.cost)
    if best is not None and DESCENT in starts:
        best = _descend(best, winding, solve_kwargs, outcomes)
    if best is None:
        resid = last_error.max_residual if last_error is not None else float("nan")
        mesh = last_error.mesh_size if last_error is not None else 0
        budget.residual = min(budget.residual, resid if np.isfinite(resid) else np.inf)
        raise SolverDidNotConverge("swing-up pipeline", tf, resid, mesh, "no start converged: "
                                   + "; ".join(f"{k}: {v}" for k, v in outcomes.items()))
    library_outcome = outcomes.get("library")
    if isinstance(library_outcome, dict) and library_outcome.get("bound") is not None:
        bound = library_outcome["bound"]
        library_outcome["above_bound"] = bool(best.cost > bound * (1 + BOUND_SLACK))
        if library_outcome["above_bound"]:
            warnings.warn(f"t_f = {tf:g} s, winding {format_winding(winding)}: no start reached "
                          f"an extremal as cheap as the stored shorter swing-up (J = {bound:.6g}, "
                          f"feasible here after a wait); returning J = {best.cost:.6g}",
                          RuntimeWarning, stacklevel=3)
    return _finish(best, tf, params, winding, starts, outcomes, inversion, t0, solve_kwargs)


def _descend(best, winding, solve_kwargs, outcomes):
    """The ``"descent"`` start (:func:`controllers.optimal.descent.descend`) within the budget."""
    budget = solve_kwargs["budget"]
    if budget.spent(f"start {DESCENT} (winding {format_winding(winding)})"):
        outcomes[DESCENT] = "not run: time limit"
        return best
    budget.step(DESCENT, start=False)
    found, outcomes[DESCENT] = descend(
        best, winding=winding, n_intervals=solve_kwargs["coarse_intervals"],
        tol=solve_kwargs["tol"], max_nodes=solve_kwargs["max_nodes"],
        max_iter=solve_kwargs["settings"].refine_newton_iterations)
    if found is not best:
        budget.found(found.cost)
    return found


def _finish(best, tf, params, winding, starts, outcomes, inversion, t0, solve_kwargs):
    best.settings["solve_seconds"] = time.perf_counter() - t0
    best.settings["starts"] = list(starts)
    for key in ("coarse_intervals", "refine_intervals", "direct_seed"):
        best.settings[key] = solve_kwargs[key]
    best.extra["starts"] = outcomes
    best.extra["winding"] = list(winding)
    if inversion is not None:
        best.extra["inversion"] = {"p_inversion": inversion.extra["p_inversion"],
                                   "cost": inversion.cost, "cart_range": inversion.cart_range,
                                   "max_force": inversion.max_force,
                                   "start": inversion.settings["start"]}
        best.extra["p_inversion"] = inversion.extra["p_inversion"]
    return best


def windings_to_solve(winding, n_links: int) -> list:
    """The windings :func:`solve` tries for its ``winding`` argument: every canonical one
    with ``|w_i| = 1`` for ``"best"``, else the one given (as a tuple)."""
    if isinstance(winding, str):
        if winding == "best":
            return canonical_windings(n_links)
        return [parse_winding(winding, n_links)]
    return [check_winding(winding, n_links)]


def _winding_outcome(tf, params, w, starts, seeds, settings, kwargs, budget):
    """(Trajectory or SolverDidNotConverge, its summary entry) of one winding of
    :func:`solve_windings`."""
    budget.start_winding(format_winding(w))
    w_solve = canonical(w)
    s = seeds.get(w_solve)
    if s is None and seeds.get(tuple(-v for v in w_solve)) is not None:
        s = mirrored(seeds[tuple(-v for v in w_solve)])
    try:
        tr = _solve_winding(tf, params, w_solve, starts, s, settings=settings, budget=budget,
                            **kwargs)
    except SolverDidNotConverge as exc:
        return exc, {"error": exc.solver_message}
    tr = mirrored(tr) if w_solve != w else tr
    budget.found(tr.cost)
    return tr, {"J": tr.cost, "start": tr.extra["start"], "max_residual": tr.max_residual,
                "cart_range": tr.cart_range, "max_force": tr.max_force,
                "solve_seconds": tr.settings["solve_seconds"]}


def solve_windings(tf: float, params: PendulumParams | None = None, *, winding="best",
                   starts=DEFAULT_STARTS, seed=None, coarse_intervals: int = 100,
                   refine_intervals: int = 200, tol: float = 1e-6, max_nodes: int = 5000,
                   direct_seed: bool = True, library=True, settings: SwingupSettings | None = None,
                   time_limit: float | None = DEFAULT_TIME_LIMIT, progress=None, jobs: int = 1):
    """:func:`solve` that also returns the extremal of every winding tried.

    ``seed`` may be one Trajectory (used for its own winding) or a dict
    {winding tuple: Trajectory}. A winding the time limit left out maps to a
    SolverDidNotConverge that says so.

    Returns
    -------
    best : Trajectory
        As :func:`solve`.
    per_winding : dict
        {winding tuple: Trajectory or SolverDidNotConverge}, the windings as requested.
    """
    tf = check_tf(tf)
    params = params if params is not None else PendulumParams()
    settings = settings if settings is not None else SwingupSettings.for_pendulum(params)
    if not isinstance(settings, SwingupSettings):
        raise TypeError(f"settings must be a SwingupSettings, got {type(settings).__name__}")
    starts = list(starts)
    unknown = [s for s in starts if s not in KNOWN_STARTS]
    if unknown:
        raise ValueError(f"unknown starts {unknown}; known: {KNOWN_STARTS}")
    if seed is not None and "continuation" not in starts:
        starts.append("continuation")
    if not starts:
        raise ValueError("starts must name at least one start")
    n = params.n_links
    requested = windings_to_solve(winding, n)
    seeds = {}
    if isinstance(seed, Trajectory):
        seeds[tuple(seed.extra.get("winding", paper_winding(n)))] = seed
    elif seed is not None:
        seeds = {tuple(k): v for k, v in dict(seed).items()}
    budget = SolveBudget(time_limit, progress)
    t0 = time.perf_counter()
    per_winding, summary = {}, {}
    kwargs = dict(coarse_intervals=coarse_intervals, refine_intervals=refine_intervals, tol=tol,
                  max_nodes=max_nodes, direct_seed=direct_seed, library=library)
    searches = len(requested) > 1 and _library_for(params, library) is None
    if checked_jobs(jobs) > 1 and searches:
        outcomes = windings_in_processes(
            _winding_outcome, [(tf, params, w, starts, seeds, settings, kwargs) for w in requested],
            [f"winding {format_winding(w)}" for w in requested], jobs, budget)
    else:
        outcomes = (None if budget.spent(f"winding {format_winding(w)}") else
                    _winding_outcome(tf, params, w, starts, seeds, settings, kwargs, budget)
                    for w in requested)
    for w, outcome in zip(requested, outcomes):
        if outcome is None:
            outcome = (SolverDidNotConverge("swing-up pipeline", tf, np.nan, 0, "not tried"),
                       {"error": "not tried: time limit"})
        per_winding[w], summary[format_winding(w)] = outcome
    solved = [tr for tr in per_winding.values() if isinstance(tr, Trajectory)]
    if not solved:
        raise SolverDidNotConverge(
            "swing-up pipeline", tf, float("nan"), 0,
            "no winding converged: " + "; ".join(f"winding {k}: {v['error']}"
                                                 for k, v in summary.items()),
            summary=failure_line(tf, _library_for(params, library), len(requested), budget,
                                 settings.longest_cold_tf))
    best = min(solved, key=lambda tr: tr.cost)
    budget.note_ran_out(best)
    best.settings["solve_seconds"] = time.perf_counter() - t0
    best.settings["winding"] = winding if isinstance(winding, str) else list(winding)
    best.extra["windings"] = summary
    return best, per_winding


def solve(tf: float, params: PendulumParams | None = None, *, winding="best",
          starts=DEFAULT_STARTS, seed=None, coarse_intervals: int = 100,
          refine_intervals: int = 200, tol: float = 1e-6, max_nodes: int = 5000,
          direct_seed: bool = True, library=True, settings: SwingupSettings | None = None,
          time_limit: float | None = DEFAULT_TIME_LIMIT, progress=None,
          jobs: int = 1) -> Trajectory:
    """The minimum-effort swing-up for time ``tf``: best indirect extremal over windings and starts.

    For every winding of the end state (``winding``, see :mod:`controllers.optimal.winding`):

    * ``"library"`` (first): the shipped extremals of that winding nearest ``tf``
      (:mod:`controllers.optimal.library`, built offline by a multi-start search and
      continuation for the shipped pendulum), rescaled in time and refined by the indirect
      solver. When that converges to at most the effort of the cheapest stored extremal of a
      shorter time (feasible at ``tf`` after waiting while hanging, so J* can never exceed it)
      the other starts are not needed and do not run. It does not apply to another model.
    * otherwise the cold starts: every start's guess is first solved by the direct method on
      ``coarse_intervals`` intervals (robust, cheap); the distinct direct optima are then
      refined by the indirect solver in order of increasing effort, and the first that converges
      is kept (so the result is the lowest-J extremal found). A direct optimum whose indirect
      refinement fails is re-solved on ``refine_intervals`` intervals and refined again. A start
      that fails is recorded and the others go on.

    With ``direct_seed=False`` the indirect solver first starts from every cold guess itself,
    with least-squares costates (:func:`controllers.optimal.indirect.fit_costate`); only the
    starts for which that fails go through the direct method as above, and the lowest-J extremal
    of all is kept. ``solve(tf, winding=(1, 1), starts=("inversion",), direct_seed=False)`` is
    the paper's fast path.

    Beyond the longest t_f of a shipped library, the cheapest stored extremal of a shorter time
    started late (refined if that is cheaper) is the answer; no cold start runs.

    The windings w and -w are mirror images with the same effort: only the canonical one
    (w_1 > 0) is solved and mirrored if -w was asked for.

    Parameters
    ----------
    tf : float
        Swing-up time (s).
    params : PendulumParams, optional
        The model (default: the paper's DIP).
    winding : "best", str or sequence of odd int
        ``"best"`` (default): the cheapest over every winding with ``|w_i| = 1``;
        or one winding, e.g. ``(1, 1)`` (the paper's end state) or ``"1,-1"``.
    starts : sequence of str
        Which starts to run (see the module docstring); ``"continuation"`` is
        added automatically when ``seed`` is given.
    seed : Trajectory or dict, optional
        A solution for a nearby t_f to continue from (used for its own
        winding), or {winding: Trajectory}.
    coarse_intervals, refine_intervals : int
        Intervals of the direct solves.
    tol : float
        Tolerance of the indirect solve (relative RMS residual of every interval).
    max_nodes : int
        Indirect mesh limit per attempt.
    direct_seed : bool
        Seed the indirect solver with direct solutions (default), or first try
        it from the guesses themselves (see above).
    library : bool or ExtremalLibrary
        Use the shipped library (default), none, or the one given.
    settings : SwingupSettings, optional
        The pipeline's tuned numbers; default :meth:`SwingupSettings.for_pendulum` of
        ``params``.
    time_limit : float or None
        Time budget (s; default :data:`DEFAULT_TIME_LIMIT`, 300 s; None: none), checked
        between windings, starts and meshes (module docstring). When it runs out, the
        cheapest extremal found is returned with a RuntimeWarning and
        ``extra["time_limit"]`` saying what was not tried.
    progress : callable, optional
        Called as ``progress(winding, step, best_J)`` before each start and refinement
        (``best_J`` the cheapest effort found so far, or None).
    jobs : int
        Processes (joblib loky) for the windings when no stored extremals apply (each is
        then a search of seconds; progress is reported as each ends). The same answer as 1,
        the default, unless the time limit runs out (every process works to its deadline).

    Returns
    -------
    Trajectory
        ``method="indirect"``; ``extra["winding"]`` the end state's winding,
        ``extra["windings"]`` {"w_1,w_2": {"J", "start", "max_residual",
        "cart_range", "max_force", "solve_seconds"} or {"error"}} for every
        winding tried; ``extra["start"]`` names the winning start,
        ``extra["starts"]`` maps that winding's starts to their outcome,
        ``extra["inversion"]`` holds the inversion-based trajectory's summary
        when that start ran; ``settings["solve_seconds"]`` is the wall time of
        the whole call. Beyond a shipped library's longest t_f the answer may be
        ``method="delayed"``: a stored or refined extremal of a shorter time
        started late (module docstring).

    Raises
    ------
    SolverDidNotConverge
        If no start converged for any winding: ``str()`` and ``summary`` are one
        line (what was tried, what to try next), ``detail`` lists every winding's
        and start's failure.
    ValueError
        For an unknown start or a malformed winding.
    """
    return solve_windings(tf, params, winding=winding, starts=starts, seed=seed,
                          coarse_intervals=coarse_intervals, refine_intervals=refine_intervals,
                          tol=tol, max_nodes=max_nodes, direct_seed=direct_seed,
                          library=library, settings=settings, time_limit=time_limit,
                          progress=progress, jobs=jobs)[0]


def sweep(tfs, params: PendulumParams | None = None, *, winding="best", starts=SWEEP_STARTS,
          progress=None, **kwargs) -> list[Trajectory]:
    """J*(t_f): :func:`solve` for each time, continuing every winding from its previous optimum.

    Parameters
    ----------
    tfs : sequence of float
        Swing-up times (s), solved in the given order.
    params : PendulumParams, optional
    winding : "best", str or sequence of odd int
        As :func:`solve`; every winding's J is in ``extra["windings"]``.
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
    out, seeds = [], {}
    for tf in tfs:
        try:
            best, per_winding = solve_windings(tf, params, winding=winding, starts=starts,
                                               seed=seeds or None, **kwargs)
            seeds.update({canonical(w): (mirrored(tr) if canonical(w) != w else tr)
                          for w, tr in per_winding.items() if isinstance(tr, Trajectory)})
        except SolverDidNotConverge as exc:
            best = exc
        out.append(best)
        if progress is not None:
            progress(tf, best)
    return out


def report(tf: float, params: PendulumParams | None = None, *, winding="best",
           starts=DEFAULT_STARTS, direct_intervals: int = 200, **kwargs):
    """Solve, cross-check and summarise one swing-up time (what ``dip-swingup solve`` prints).

    The cross-check is the minimum test: the direct method on ``direct_intervals`` intervals,
    seeded from the optimum, must not descend below it by more than its discretisation error
    (``direct_descent``, the relative drop, is about 1e-6 at 200 intervals on a minimum; a
    saddle or maximum gives way by orders more).

    Parameters
    ----------
    tf : float
        Swing-up time (s).
    params : PendulumParams, optional
    winding : "best", str or sequence of odd int
        Passed to :func:`solve`.
    starts : sequence of str
        Passed to :func:`solve`.
    direct_intervals : int
        Intervals of the direct cross-check (started from the optimum).
    **kwargs
        Passed to :func:`solve`.

    Returns
    -------
    summary : dict
        JSON-serialisable: tf, winding, windings (per winding: J, start, ...), p_inversion,
        J_inversion (both for the optimum's winding; None, with inversion_error, where
        Graichen's BVP did not converge), J_optimal, J_direct, direct_descent, cart ranges
        (m), peak forces (N), max_residual, solve_seconds, method, start, starts, mesh_nodes;
        time_limit (as the optimum's ``extra``) only when the time limit ran out.
    optimum, inversion, direct : Trajectory
        ``inversion`` is None where it did not converge.
    """
    params = params if params is not None else PendulumParams()
    optimum = solve(tf, params, winding=winding, starts=starts, **kwargs)
    w = tuple(optimum.extra["winding"])
    try:
        inversion, inversion_error = solve_inversion(tf, params, winding=w), None
    except SolverDidNotConverge as exc:
        # Graichen's BVP need not have a solution for every winding and t_f; the
        # optimum does not depend on it.
        inversion, inversion_error = None, exc.solver_message
    direct = solve_direct(tf, params, guess=optimum, n_intervals=direct_intervals,
                          start="optimum", winding=w)
    summary = {
        "tf": optimum.tf, "winding": list(w),
        "windings": optimum.extra["windings"],
        "p_inversion": None if inversion is None else list(inversion.extra["p_inversion"]),
        "J_inversion": None if inversion is None else inversion.cost,
        "inversion_error": inversion_error,
        "J_optimal": optimum.cost, "J_direct": direct.cost, "direct_intervals": direct_intervals,
        "direct_descent": (optimum.cost - direct.cost) / optimum.cost,
        "cart_range_inversion": None if inversion is None else inversion.cart_range,
        "cart_range_optimal": optimum.cart_range,
        "max_force_inversion": None if inversion is None else inversion.max_force,
        "max_force_optimal": optimum.max_force,
        "max_residual": optimum.max_residual, "solve_seconds": optimum.settings["solve_seconds"],
        "method": optimum.method, "start": optimum.extra["start"],
        "starts": optimum.extra["starts"], "mesh_nodes": optimum.settings["mesh_nodes"],
    }
    if "time_limit" in optimum.extra:
        summary["time_limit"] = optimum.extra["time_limit"]
    return summary, optimum, inversion, direct
