"""The offline search that builds an extremal library (:mod:`controllers.optimal.library`).

The build, per canonical winding (:mod:`controllers.optimal.winding`) and every t_f of
a grid:

1. multi-start: the direct method (Hermite-Simpson, ``SEARCH_INTERVALS``
   intervals) from every guess of :func:`search_guesses` (the pipeline's
   inversion-based and shape guesses and a family of sine perturbations of
   every link), the distinct optima refined (direct on ``REFINE_INTERVALS``
   intervals, then the indirect TPBVP) and the cheapest extremal kept;
2. continuation sweeps up, down and up the grid: the neighbour's extremal,
   rescaled in time, refined by the indirect solver and (more robust) by the
   direct method then the indirect one, and (upwards) the neighbour started
   late (:func:`controllers.optimal.swingup.delayed`: waiting while hanging is free)
   through the direct method, each kept where cheaper; where these converge
   J*(t_f) cannot rise along the grid;
3. the check that each is a minimum, not only a stationary point: a direct
   solve on :func:`refine_intervals` intervals seeded from it must not descend
   (``direct_cost``; a descent is refined by the indirect solver and taken);
4. every entry that still costs more than the one before it is re-solved from the
   library's own start (whose fallback starts the shorter one late), kept if cheaper.

``search="solve"`` (``dip-swingup library``'s default) replaces step 1 by what
:func:`controllers.optimal.swingup.solve` finds at each t_f from its ``"transfer"`` and cold
starts: tens of times cheaper for a pendulum close enough to a shipped one.

``--improve FILE`` runs steps 2 and 3 only, from the extremals of FILE;
``--resample FILE`` only stores FILE's extremals with ``SAMPLES`` samples.

Rebuild (the search on the 0.1 s grid takes about 40 minutes on 2 cores; the DIP's
shipped file then had the 0.05 s points in between added, in about 4 minutes)::

    python -m controllers.optimal.library_build --out controllers/optimal/extremals/dip.npz --jobs 2
    python -m controllers.optimal.library_build --densify controllers/optimal/extremals/dip.npz --step 0.05 \
        --out controllers/optimal/extremals/dip.npz

``--densify FILE`` adds the times of the grid FILE does not hold, each solved from
FILE's own extremals (:func:`densified`): the shipped grid is dense enough that
:func:`controllers.optimal.swingup.solve` stretches a stored extremal by at most 0.025 s,
which its indirect solver takes in one go.
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time

import numpy as np

from dip_env.model import PendulumParams

from controllers.errors import SolverDidNotConverge
from controllers.optimal.library import (FORMAT_NAME, FORMAT_VERSION, REFINE_INTERVALS, SAMPLES,
                                         SHIPPED_PATH, ExtremalLibrary, refine_intervals)
from controllers.optimal.direct import solve_direct
from controllers.optimal.indirect import solve_indirect
from controllers.optimal.inversion import solve_inversion
from controllers.optimal.guesses import SHAPE_STARTS, delayed, shape_guess
from controllers.optimal.swingup import COLD_STARTS, solve
from controllers.optimal.trajectory import Trajectory
from controllers.optimal.winding import canonical_windings, check_winding, format_winding

__all__ = ["build_library", "densified", "resampled", "search_guesses", "DEFAULT_GRID"]

#: Swing-up times (s) of the shipped library.
DEFAULT_GRID = tuple(np.round(np.arange(1.5, 6.0 + 1e-9, 0.1), 10))
#: Direct intervals of the multi-start search.
SEARCH_INTERVALS = 80
#: Sine perturbations of the search: amplitudes (rad) and multiples of pi / t_f.
SINE_AMPLITUDES, SINE_HARMONICS = (-2.0, -1.0, 0.0, 1.0, 2.0), (1, 2)
#: Distinct direct optima of the search refined per t_f, cheapest first.
REFINED_PER_TF = 3
#: A direct solve from an extremal that ends this much lower (relative) counts as a descent.
DESCENT_TOLERANCE = 1e-4
#: Step 1's kinds (:func:`build_library`'s ``search``).
SEARCHES = ("multistart", "solve")


def time_grid(tf_min: float, tf_max: float, step: float) -> np.ndarray:
    """Swing-up times from ``tf_min`` to ``tf_max`` (s) in steps of ``step``, rounded to
    1e-10 s so that they match the stored times exactly."""
    n = int(round((tf_max - tf_min) / step))
    return np.round(tf_min + step * np.arange(n + 1), 10)


def search_guesses(tf: float, params: PendulumParams, winding) -> list:
    """The guesses of the multi-start search for one t_f and winding.

    The pipeline's own (inversion-based when it converges, the shape guesses of
    :func:`controllers.optimal.swingup.shape_guess`), then th_i(t) = pi w_i (1 - cos(w t)) / 2
    + a_i sin(k w t), w = pi / t_f, cart at rest, u = 0, for every combination of
    amplitudes a_i in ``SINE_AMPLITUDES`` on the first and the last link and k in
    ``SINE_HARMONICS``.

    Returns
    -------
    list of (label, Trajectory)
    """
    n = params.n_links
    out = []
    try:
        out.append(("inversion", solve_inversion(tf, params, winding=winding)))
    except SolverDidNotConverge:
        pass
    out += [(kind, shape_guess(tf, params, kind, winding=winding)) for kind in SHAPE_STARTS]
    t = np.linspace(0.0, tf, 81)
    w = np.pi / tf
    ends = np.pi * np.asarray(winding, float)[:, None]
    links = sorted({0, n - 1})
    for amps in itertools.product(SINE_AMPLITUDES, repeat=len(links)):
        for k in SINE_HARMONICS:
            a = np.zeros((n, 1))
            a[links, 0] = amps
            th = 0.5 * ends * (1 - np.cos(w * t)) + a * np.sin(k * w * t)
            thd = 0.5 * ends * w * np.sin(w * t) + a * k * w * np.cos(k * w * t)
            thdd = 0.5 * ends * w ** 2 * np.cos(w * t) - a * (k * w) ** 2 * np.sin(k * w * t)
            zeros = np.zeros((1, t.size))
            x = np.vstack([zeros, th, zeros, thd])
            xd = np.vstack([zeros, thd, zeros, thdd])
            out.append((f"sine a={tuple(float(v) for v in amps)} k={k}",
                        Trajectory(t=t, x=x.T, u=np.zeros(t.size), x_dot=xd.T, params=params,
                                   tf=tf, cost=0.0, max_residual=float("nan"), method="guess")))
    return out


def _refine(guess, tf, winding, tol, n_intervals=None):
    """The direct method from ``guess`` (rescaled to ``tf``; on ``n_intervals``, default
    :func:`refine_intervals`), then the indirect TPBVP; None if either fails."""
    n_intervals = refine_intervals(tf) if n_intervals is None else int(n_intervals)
    try:
        direct = solve_direct(tf, guess.params, guess=guess, n_intervals=n_intervals,
                              winding=winding)
        return solve_indirect(direct, tol=tol, winding=winding)
    except SolverDidNotConverge:
        return None


def _indirect(guess, tf, winding, tol):

    try:
        return solve_indirect(guess, tf=tf, tol=tol, winding=winding)
    except SolverDidNotConverge:
        return None


def _say(log, winding, text):
    if log:
        print(f"[{format_winding(winding)}] {text}", file=sys.stderr, flush=True)


def _search(params, winding, grid, tol, log, search="multistart"):
    """Step 1: the search at every t_f; {tf: extremal}."""
    best = {}
    if search == "solve":
        for tf in grid:
            try:
                tr = solve(tf, params, winding=winding, starts=("transfer",) + COLD_STARTS,
                           tol=tol, time_limit=None)
            except SolverDidNotConverge:
                _say(log, winding, f"tf={tf:.2f} solve: no start converged")
                continue
            _keep(best, tf, tr, f"search (solve, {tr.extra['start']} start)")
            _say(log, winding, f"tf={tf:.2f} solve: {tr.cost:.4f} ({tr.extra['start']} start)")
        return best
    for tf in grid:
        optima = []
        for label, guess in search_guesses(tf, params, winding):
            try:
                d = solve_direct(tf, params, guess=guess, n_intervals=SEARCH_INTERVALS,
                                 winding=winding, start=label)
            except SolverDidNotConverge:
                continue
            if all(abs(d.cost - o.cost) > 1e-6 * o.cost for o in optima):
                optima.append(d)
        optima.sort(key=lambda d: d.cost)
        for d in optima[:REFINED_PER_TF]:
            _keep(best, tf, _refine(d, tf, winding, tol), f"search ({d.extra['start']})")
        _say(log, winding, f"tf={tf:.2f} search: {len(optima)} direct optima, best extremal "
                           f"{best[tf].cost if tf in best else float('nan'):.4f}")
    return best


def _keep(best, tf, cand, how):
    if cand is not None and (tf not in best or cand.cost < best[tf].cost * (1 - 1e-9)):
        cand.extra["found_by"] = how
        best[tf] = cand
        return True
    return False


def _continue_and_check(params, winding, grid, tol, log, best):
    """Steps 2 and 3 from the extremals ``best`` ({tf: Trajectory}); the library rows."""
    for sweep in ("up", "down", "up"):
        order = list(grid) if sweep == "up" else list(grid)[::-1]
        for prev, tf in zip(order[:-1], order[1:]):
            if prev not in best:
                continue
            _keep(best, tf, _indirect(best[prev], tf, winding, tol), f"continuation from {prev:g}")
            # The direct method is robust where the indirect solver is not, most of all
            # when squeezing a swing-up into a shorter time.
            _keep(best, tf, _refine(best[prev], tf, winding, tol),
                  f"continuation from {prev:g} (direct)")
            if sweep == "up":
                _keep(best, tf, _refine(delayed(best[prev], tf), tf, winding, tol),
                      f"delayed from {prev:g}")
        _say(log, winding, f"sweep {sweep}: " + ", ".join(
            f"{best[t].cost:.3f}" if t in best else "-" for t in grid))
    rows = []
    for tf in grid:
        if tf not in best:
            _say(log, winding, f"tf={tf:.2f}: no extremal")
            continue
        rows.append(_checked_row(params, winding, tf, best[tf], tol, log))
    return rows


def _checked_row(params, winding, tf, tr, tol, log, samples=SAMPLES):
    """Step 3 for one extremal, and its library row: a direct solve on
    :func:`refine_intervals` intervals seeded from it; a descent is refined by the
    indirect solver and taken."""
    K = refine_intervals(tf)
    check = solve_direct(tf, params, guess=tr, n_intervals=K, winding=winding)
    if check.cost < tr.cost * (1 - DESCENT_TOLERANCE):
        _say(log, winding, f"tf={tf:.2f}: direct descends from {tr.cost:.4f} to "
                           f"{check.cost:.4f}")
        better = _indirect(check, tf, winding, tol)
        if better is not None and better.cost < tr.cost:
            better.extra["found_by"] = tr.extra.get("found_by", "") + ", direct descent"
            tr = better
            check = solve_direct(tf, params, guess=tr, n_intervals=K, winding=winding)
    s = np.linspace(0.0, tf, samples)
    return dict(tf=tf, winding=list(winding), cost=tr.cost, direct_cost=check.cost,
                max_residual=tr.max_residual, x=tr.state(s), costate=tr.costate_at(s),
                u=tr.control(s), found_by=tr.extra.get("found_by", ""))


def _library_rows(lib):
    found_by = lib.metadata.get("found_by", [""] * lib.tf.size)
    return [dict(tf=float(lib.tf[i]), winding=[int(v) for v in lib.winding[i]],
                 cost=float(lib.cost[i]), direct_cost=float(lib.direct_cost[i]),
                 max_residual=float(lib.max_residual[i]), x=lib.x[i], costate=lib.costate[i],
                 u=lib.u[i], found_by=found_by[i]) for i in range(lib.tf.size)]


def _with_rows(lib, rows, meta):
    rows = sorted(rows, key=lambda r: (lib.windings.index(tuple(r["winding"])), r["tf"]))
    arrays = {k: np.array([r[k] for r in rows]) for k in
              ("tf", "winding", "cost", "direct_cost", "max_residual")}
    arrays.update({k: np.array([np.asarray(r[k], np.float32) for r in rows])
                   for k in ("x", "costate", "u")})
    return ExtremalLibrary(arrays, dict(meta, found_by=[r["found_by"] for r in rows]))


def densified(lib: ExtremalLibrary, times, *, tol: float = 1e-6, log: bool = True,
              command: str = "") -> ExtremalLibrary:
    """``lib`` with extremals added at ``times`` (s) for every stored winding.

    Each new extremal is what :func:`controllers.optimal.swingup.solve` finds from the
    library itself (its ``"library"`` start: both stored neighbours refined, the
    direct method and the neighbour below started late as fallbacks), checked by
    step 3. Then, per winding up the merged grid, an entry that costs more than
    the one before it is re-solved from the library start (its fallback starts
    the shorter one late), so J*(t_f) does not rise along the grid.

    Raises
    ------
    SolverDidNotConverge
        If a new time cannot be solved from the library.
    """
    t0 = time.perf_counter()
    params = lib.params
    rows = _library_rows(lib)
    for w in lib.windings:
        stored = set(np.round(lib.tf[lib.indices(w)], 9))
        for tf in sorted(float(t) for t in times if round(float(t), 9) not in stored):
            tr = solve(tf, params, winding=w, starts=("library",), library=lib, tol=tol)
            tr.extra["found_by"] = "densified from the library start"
            # The library start stops at the first neighbour that converges; offline
            # both run, since the two may lie on different local minima.
            for i in lib.neighbours(tf, w):
                other = _indirect(lib.trajectory(i), tf, w, tol)
                if other is not None and other.cost < tr.cost * (1 - 1e-9):
                    other.extra["found_by"] = f"densified from the entry at {lib.tf[i]:g}"
                    tr = other
            rows.append(_checked_row(params, w, tf, tr, tol, log))
            _say(log, w, f"tf={tf:.3f}: J = {rows[-1]['cost']:.5f}")
    meta = dict(lib.metadata, grid=sorted({r["tf"] for r in rows}))
    merged = _with_rows(lib, rows, meta)
    rows = _rises_resolved(merged, tol, log)
    previous = {k: v for k, v in lib.metadata.items() if k not in ("params", "found_by")}
    meta = dict(lib.metadata, grid=sorted({r["tf"] for r in rows}), command=command,
                build_seconds=time.perf_counter() - t0, previous=previous)
    return _with_rows(merged, rows, meta)


def _rises_resolved(lib: ExtremalLibrary, tol: float, log: bool) -> list:
    """The rows of ``lib`` with every entry that costs more than the one before it (per
    winding, up the grid) re-solved from the library start, whose fallback starts the
    shorter one late (waiting while hanging is free, so J* cannot rise); kept if cheaper."""
    rows = _library_rows(lib)
    for w in lib.windings:
        idx = lib.indices(w)
        for prev, i in zip(idx[:-1], idx[1:]):
            if rows[i]["cost"] <= rows[prev]["cost"] * (1 + 1e-9):
                continue
            tf = float(lib.tf[i])
            try:
                tr = solve(tf, lib.params, winding=w, starts=("library",), library=lib, tol=tol,
                           time_limit=None)
            except SolverDidNotConverge:
                _say(log, w, f"tf={tf:.3f}: rising entry kept, re-solving it failed")
                continue
            if tr.cost < rows[i]["cost"]:
                tr.extra["found_by"] = f"re-solved below the entry at {lib.tf[prev]:g}"
                rows[i] = _checked_row(lib.params, w, tf, tr, tol, log)
                _say(log, w, f"tf={tf:.3f}: rising entry re-solved, J = {rows[i]['cost']:.5f}")
    return rows


def _build_winding(args):
    """All grid entries of one winding (run in a worker process): search, continuation,
    check; or, given ``start`` entries ({tf: Trajectory}), continuation and check only."""
    params_dict, winding, grid, tol, log, start, search = args
    params = PendulumParams.from_dict(params_dict)
    if start is None:
        best = _search(params, winding, grid, tol, log, search)
    else:
        best = {}
        for tf, tr in start.items():
            _keep(best, tf, _indirect(tr, tf, winding, tol), "stored")
    return _continue_and_check(params, winding, grid, tol, log, best)


def resampled(lib: ExtremalLibrary, samples: int = SAMPLES, *, tol: float = 1e-6,
              command: str = "") -> ExtremalLibrary:
    """The same extremals stored with ``samples`` samples each.

    Every entry is re-solved at its own t_f (indirect from the stored samples, or
    the direct method on :func:`refine_intervals` intervals then the indirect
    one) and must come back with the stored effort (relative 1e-7).

    Raises
    ------
    SolverDidNotConverge
        If an entry cannot be re-solved to its stored effort.
    """
    rows = {k: [] for k in ("x", "costate", "u")}
    for i in range(lib.tf.size):
        tf, w = float(lib.tf[i]), tuple(int(v) for v in lib.winding[i])
        stored = lib.trajectory(i)
        tr = None
        for attempt in (lambda: _indirect(stored, tf, w, tol), lambda: _refine(stored, tf, w, tol),
                        lambda: _refine(stored, tf, w, tol, 2 * refine_intervals(tf))):
            cand = attempt()
            if cand is not None and abs(cand.cost - lib.cost[i]) <= 1e-7 * lib.cost[i]:
                tr = cand
                break
        if tr is None:
            raise SolverDidNotConverge("library resampling", tf, float("nan"), 0,
                                       f"entry {i} (winding {format_winding(w)}) did not come "
                                       f"back to J = {lib.cost[i]:.9g}")
        t = np.linspace(0.0, tf, int(samples))
        rows["x"].append(tr.state(t))
        rows["costate"].append(tr.costate_at(t))
        rows["u"].append(tr.control(t))
    arrays = dict(tf=lib.tf, winding=lib.winding, cost=lib.cost, direct_cost=lib.direct_cost,
                  max_residual=lib.max_residual, **{k: np.array(v) for k, v in rows.items()})
    meta = dict(lib.metadata, samples=int(samples),
                resampled={"from_samples": int(lib.x.shape[1]), "command": command})
    return ExtremalLibrary(arrays, meta)


def build_library(params: PendulumParams | None = None, grid=DEFAULT_GRID, windings=None, *,
                  tol: float = 1e-6, jobs: int = 1, log: bool = True, command: str = "",
                  start: ExtremalLibrary | None = None,
                  search: str = "multistart") -> ExtremalLibrary:
    """Search, continue and check the extremals of every winding over ``grid`` (module docstring).

    Parameters
    ----------
    params : PendulumParams, optional
        The model (default the shipped pendulum).
    grid : sequence of float
        Increasing swing-up times (s).
    windings : sequence of tuple of int, optional
        Default :func:`controllers.optimal.winding.canonical_windings` (every ``|w_i| = 1``).
    tol : float
        Indirect tolerance.
    jobs : int
        Worker processes (one winding each).
    log : bool
        Progress on stderr.
    command : str
        Recorded in the metadata as the command that built it.
    start : ExtremalLibrary, optional
        Skip the search: continue and check from this library's extremals (same
        model), e.g. after a change of the refinement. Its build history is kept
        in the metadata (``"previous"``).
    search : {"multistart", "solve"}
        Step 1: the multi-start search of the module docstring (how the shipped libraries
        were built), or what :func:`controllers.optimal.swingup.solve` finds at each t_f from
        its ``"transfer"`` and cold starts (the nearest shipped pendulum's extremals carried
        over: tens of times cheaper, and as good where they carry over well), both followed
        by steps 2 and 3.
    """
    if search not in SEARCHES:
        raise ValueError(f"search must be one of {SEARCHES}, got {search!r}")
    params = params if params is not None else (start.params if start is not None
                                                else PendulumParams())
    if start is not None and not start.applies_to(params):
        raise ValueError("the start library was built for another model")
    grid = [float(t) for t in grid]
    if not grid or any(b <= a for a, b in zip(grid[:-1], grid[1:])):
        raise ValueError("grid must be a non-empty increasing sequence of times")
    windings = (canonical_windings(params.n_links) if windings is None
                else [check_winding(w, params.n_links) for w in windings])
    t0 = time.perf_counter()
    tasks = [(params.to_dict(), tuple(w), grid, tol, log, None if start is None else
              {float(start.tf[i]): start.trajectory(i) for i in start.indices(w)}, search)
             for w in windings]
    if jobs > 1:
        import multiprocessing

        with multiprocessing.get_context("spawn").Pool(min(jobs, len(tasks))) as pool:
            parts = pool.map(_build_winding, tasks)
    else:
        parts = [_build_winding(t) for t in tasks]
    rows = [r for part in parts for r in part]
    arrays = {k: np.array([r[k] for r in rows]) for k in
              ("tf", "winding", "cost", "direct_cost", "max_residual", "x", "costate", "u")}
    meta = {"format": FORMAT_NAME, "format_version": FORMAT_VERSION, "params": params.to_dict(),
            "grid": grid, "windings": [list(w) for w in windings], "tol": tol,
            "samples": SAMPLES, "search_intervals": SEARCH_INTERVALS,
            "refine_intervals": REFINE_INTERVALS, "sine_amplitudes": list(SINE_AMPLITUDES),
            "sine_harmonics": list(SINE_HARMONICS), "refined_per_tf": REFINED_PER_TF,
            "search": search, "found_by": [r["found_by"] for r in rows], "command": command,
            "build_seconds": time.perf_counter() - t0}
    if start is not None:
        previous = {k: v for k, v in start.metadata.items() if k not in ("params", "found_by")}
        meta["previous"] = previous
    built = ExtremalLibrary(arrays, meta)
    rows = _rises_resolved(built, tol, log)
    meta["build_seconds"] = time.perf_counter() - t0
    return _with_rows(built, rows, meta)


def main(argv=None) -> int:
    """``python -m controllers.optimal.library_build``: build or rebuild a library file."""
    parser = argparse.ArgumentParser(description="Build the extremal library (offline search).")
    parser.add_argument("--out", default=str(SHIPPED_PATH), help="output .npz")
    parser.add_argument("--tf-min", type=float, default=DEFAULT_GRID[0])
    parser.add_argument("--tf-max", type=float, default=DEFAULT_GRID[-1])
    parser.add_argument("--step", type=float, default=0.1)
    parser.add_argument("--windings", help="semicolon-separated windings, e.g. '1,1;1,-1' "
                                           "(default every canonical |w_i| = 1)")
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--improve", metavar="NPZ",
                        help="skip the search: continue and check from this library's extremals")
    parser.add_argument("--resample", metavar="NPZ",
                        help="only store this library's extremals with SAMPLES samples each")
    parser.add_argument("--densify", metavar="NPZ",
                        help="add extremals to this library at the times of --tf-min, --tf-max "
                             "and --step it does not hold")
    args = parser.parse_args(argv)
    grid = time_grid(args.tf_min, args.tf_max, args.step)
    windings = None
    if args.windings:
        windings = [tuple(int(v) for v in w.split(",")) for w in args.windings.split(";")]
    command = "python -m controllers.optimal.library " + " ".join(argv if argv is not None
                                                          else sys.argv[1:])
    if args.resample:
        lib = resampled(ExtremalLibrary.load(args.resample),
                        command="python -m controllers.optimal.library " + " ".join(
                            argv if argv is not None else sys.argv[1:]))
        print(f"{lib.save(args.out)}: {lib.tf.size} extremals, {lib.x.shape[1]} samples each")
        return 0
    if args.densify:
        lib = densified(ExtremalLibrary.load(args.densify), grid, command=command)
        print(f"{lib.save(args.out)}: {lib.tf.size} extremals, "
              f"{lib.metadata['build_seconds']:.0f} s")
        return 0
    start = ExtremalLibrary.load(args.improve) if args.improve else None
    lib = build_library(grid=grid, windings=windings, jobs=args.jobs, command=command,
                        start=start)
    path = lib.save(args.out)
    print(f"{path}: {lib.tf.size} extremals, {lib.metadata['build_seconds']:.0f} s")
    for w in lib.windings:
        idx = lib.indices(w)
        print(f"  winding {format_winding(w)}: " + ", ".join(
            f"J*({lib.tf[i]:g}) = {lib.cost[i]:.4f}" for i in idx))
    return 0


if __name__ == "__main__":
    sys.exit(main())
