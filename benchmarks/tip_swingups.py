"""The triple pendulum's minimum-effort swing-ups: J*(t_f) per winding, cross-checked.

For the shipped ``tip`` pendulum, every canonical winding of the upright end state
(:func:`controllers.optimal.winding.canonical_windings`: (1,1,1), (1,1,-1), (1,-1,1),
(1,-1,-1); their mirror images cost the same) and every swing-up time of ``--tfs``:

1. at the anchor time ``--anchor``, the package's pipeline as a user calls it:
   ``solve(tf, tip, winding=w)`` (its cold starts; the shipped extremal library is
   the DIP's and does not apply), timed; recorded as ``pipeline``;
2. at the anchor time too, a multi-start: the direct method
   (Hermite-Simpson, 100 intervals) from the 27 guesses th_i(t) = pi w_i (1 - cos(w t))/2
   + a_i sin(2 w t), w = pi / t_f, a_i in {-1, 0, 1} for every link; the three
   cheapest distinct direct optima are refined by the indirect solver
   (``solve(..., starts=("continuation",), seed=direct)``). For N = 3 the pipeline's
   cold starts miss cheap extremals (see the ``pipeline`` entries of the anchor against the
   search's), so the search is needed;
3. continuation away from the anchor, down to the shortest time and up to the
   longest: each time's best extremal seeds its neighbour's (squeezed in time, or
   started late: waiting while hanging is free), through halfway times where the
   solver does not converge over the whole step, and where even that fails the
   multi-start of step 2 at that time; then once more upwards through the whole
   grid (the shorter extremal started late), keeping the cheaper one each time;
4. the cross-check of every extremal kept: the direct method seeded from it on
   ``--check-intervals`` (two mesh sizes). Both must agree with the indirect J to
   their discretisation error and must not descend (a descent would mean a saddle).

Recorded per (t_f, winding): J (N^2 s), the direct J at both mesh sizes, the peak
force (N), the cart's range and its largest excursion |x| (m), the indirect
residual, how the extremal was found, and the wall time this script spent on
the entry (``seconds``: the solves that found it and its checks). The summary gives, for the pendulum file's
force limit and track, the shortest time on the grid at which some winding's
optimum stays within both, and the envelope J*(t_f) over windings.

The extremals found are also written as an extremal library
(:class:`controllers.optimal.library.ExtremalLibrary`) for the triple, which
:mod:`dip_swingup.catalog` refines its tracking references from.

Run (about 20 minutes of CPU time)::

    python benchmarks/tip_swingups.py --jobs 2 \\
        --json benchmarks/results/tip_swingups.json \\
        --plot docs/swingup/tip_effort_curve.png \\
        --library controllers/optimal/extremals/tip.npz

``--resume`` keeps the entries of an earlier run (its JSON and library) and solves
only the times and windings they lack, continuing from the stored extremals of the
same winding (searching where that fails); the JSON lists every command.

``--summarise-only`` re-reads the JSON and recomputes the summary and the plot
without solving; after a change of the force limit or the track in ``tip.yaml``
(neither constrains the swing-up problem) it also records the new pendulum in the
JSON and, with ``--library``, in the library.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np

from controllers.errors import SolverDidNotConverge
from controllers.optimal.direct import solve_direct
from controllers.optimal.library import FORMAT_NAME, FORMAT_VERSION, SAMPLES, ExtremalLibrary
from controllers.optimal.plots import plot_effort_curve
from controllers.optimal.swingup import solve
from controllers.optimal.trajectory import Trajectory
from controllers.optimal.winding import canonical_windings, format_winding
from dip_env.model import PendulumParams
from dip_env.model.pendulums import load_pendulum

DEFAULT_TFS = (1.8, 2.0, 2.1, 2.2, 2.5, 3.0, 3.5, 4.0)
ANCHOR = 2.5
SEARCH_INTERVALS = 100
SEARCH_AMPLITUDES = (-1.0, 0.0, 1.0)
REFINED = 3
#: Jahn, Watermann and Reger's swing-up time on their rig (s).
JAHN_TF = 2.1


def search_guess(tf: float, params: PendulumParams, winding, amplitudes) -> Trajectory:
    """The guess of step 2: a cosine rise of every link plus a_i sin(2 pi t / t_f), cart at
    rest, u = 0."""
    t = np.linspace(0.0, tf, 81)
    w = np.pi / tf
    ends = np.pi * np.asarray(winding, float)[:, None]
    a = np.asarray(amplitudes, float)[:, None]
    th = 0.5 * ends * (1 - np.cos(w * t)) + a * np.sin(2 * w * t)
    thd = 0.5 * ends * w * np.sin(w * t) + a * 2 * w * np.cos(2 * w * t)
    thdd = 0.5 * ends * w ** 2 * np.cos(w * t) - a * (2 * w) ** 2 * np.sin(2 * w * t)
    zeros = np.zeros((1, t.size))
    return Trajectory(t=t, x=np.vstack([zeros, th, zeros, thd]).T, u=np.zeros(t.size),
                      x_dot=np.vstack([zeros, thd, zeros, thdd]).T, params=params, tf=tf,
                      cost=0.0, max_residual=float("nan"), method="guess",
                      extra={"amplitudes": list(amplitudes)})


def _refine_from(guess, tf, params, winding):
    """The indirect extremal the pipeline reaches from one guess or seed (None if none)."""
    try:
        return solve(tf, params, winding=winding, starts=("continuation",), seed=guess,
                     library=False)
    except SolverDidNotConverge:
        return None


def _continue(seed, tf, params, winding, depth=2):
    """The extremal at ``tf`` continued from ``seed`` (another time's), through halfway
    times where the step is too long for the solver; None if none converges."""
    tr = _refine_from(seed, tf, params, winding)
    if tr is not None or depth == 0:
        return tr
    mid = _continue(seed, round(0.5 * (seed.tf + tf), 6), params, winding, depth - 1)
    return None if mid is None else _continue(mid, tf, params, winding, depth - 1)


def _search(tf, params, winding, log):
    """Step 2: the multi-start at one time; returns the cheapest extremal and a note."""
    optima = []
    for amps in itertools.product(SEARCH_AMPLITUDES, repeat=params.n_links):
        try:
            d = solve_direct(tf, params, guess=search_guess(tf, params, winding, amps),
                             n_intervals=SEARCH_INTERVALS, winding=winding)
        except SolverDidNotConverge:
            continue
        if all(abs(d.cost - o.cost) > 1e-6 * o.cost for o in optima):
            d.extra["amplitudes"] = list(amps)
            optima.append(d)
    optima.sort(key=lambda d: d.cost)
    best = None
    for d in optima[:REFINED]:
        tr = _refine_from(d, tf, params, winding)
        if tr is not None and (best is None or tr.cost < best.cost):
            tr.extra["found_by"] = f"search a={tuple(d.extra['amplitudes'])}"
            best = tr
    log(f"search at {tf:g} s: {len(optima)} distinct direct optima "
        f"({', '.join(f'{d.cost:.1f}' for d in optima[:6])}, ...); best extremal "
        f"{best.cost if best is not None else float('nan'):.4f}")
    return best


def _winding_entries(args):
    """Steps 1-4 for one winding (run in a worker process)."""
    params_dict, winding, tfs, anchor, check_intervals = args
    params = PendulumParams.from_dict(params_dict)
    winding = tuple(winding)
    label = format_winding(winding)

    def log(text):
        print(f"[{label}] {text}", file=sys.stderr, flush=True)

    best, pipeline, spent = {}, {}, {tf: 0.0 for tf in tfs}

    def keep(tf, cand, how):
        if cand is not None and (tf not in best or cand.cost < best[tf].cost * (1 - 1e-9)):
            cand.extra["found_by"] = cand.extra.get("found_by", how) if how == "search" else how
            best[tf] = cand

    def visit(tf, seed_tf):
        t0 = time.perf_counter()
        if tf == anchor:
            try:
                tr = solve(tf, params, winding=winding, library=False)
                pipeline[tf] = {"J": tr.cost, "seconds": time.perf_counter() - t0,
                                "start": tr.extra["start"], "max_force": tr.max_force,
                                "cart_range": tr.cart_range}
                keep(tf, tr, f"pipeline ({tr.extra['start']} start)")
            except SolverDidNotConverge as exc:
                pipeline[tf] = {"J": None, "seconds": time.perf_counter() - t0,
                                "error": exc.solver_message}
            keep(tf, _search(tf, params, winding, log), "search")
        if seed_tf is not None and seed_tf in best:
            keep(tf, _continue(best[seed_tf], tf, params, winding),
                 f"continuation from {seed_tf:g} s")
        if tf not in best:
            # The continuation failed even in halfway steps: search this time too.
            keep(tf, _search(tf, params, winding, log), "search")
        spent[tf] += time.perf_counter() - t0
        log(f"t_f = {tf:g} s: best "
            f"{best[tf].cost if tf in best else float('nan'):.4f}")

    i_anchor = tfs.index(anchor)
    visit(anchor, None)
    for i in range(i_anchor - 1, -1, -1):
        visit(tfs[i], tfs[i + 1])
    for i in range(i_anchor + 1, len(tfs)):
        visit(tfs[i], tfs[i - 1])
    for prev, tf in zip(tfs[:-1], tfs[1:]):
        # The upward pass: a cheaper extremal of a shorter time, started late.
        t0 = time.perf_counter()
        if prev in best:
            keep(tf, _refine_from(best[prev], tf, params, winding), f"delayed from {prev:g} s")
        spent[tf] += time.perf_counter() - t0

    entries, extremals = [], []
    for tf in tfs:
        entry, row = _checked_entry(tf, best.get(tf), params, winding, check_intervals, log)
        entry["pipeline"] = pipeline.get(tf)
        entry["seconds"] = spent[tf] + entry.pop("check_seconds")
        entries.append(entry)
        if row is not None:
            extremals.append(row)
    return entries, extremals


def _checked_entry(tf, tr, params, winding, check_intervals, log):
    """Step 4 for one extremal: its JSON entry and its library row (None if none)."""
    entry = {"tf": tf, "winding": list(winding)}
    if tr is None:
        entry.update({"error": "no extremal found", "check_seconds": 0.0})
        return entry, None
    t0 = time.perf_counter()
    checks = {}
    for k in check_intervals:
        try:
            checks[str(k)] = solve_direct(tf, params, guess=tr, n_intervals=k,
                                          winding=winding).cost
        except SolverDidNotConverge as exc:
            checks[str(k)] = None
            log(f"t_f = {tf:g} s: direct check on {k} intervals failed "
                f"({exc.solver_message})")
    xs = tr.state(np.linspace(0.0, tf, 2001))[:, 0]
    entry.update({
        "J": tr.cost, "J_direct": checks,
        "direct_relative_difference": {k: None if v is None else (v - tr.cost) / tr.cost
                                       for k, v in checks.items()},
        "max_force": tr.max_force, "cart_range": tr.cart_range,
        "cart_excursion": float(np.abs(xs).max()), "max_residual": tr.max_residual,
        "found_by": tr.extra["found_by"], "check_seconds": time.perf_counter() - t0,
    })
    ss = np.linspace(0.0, tf, SAMPLES)
    row = dict(tf=tf, winding=list(winding), cost=tr.cost,
               direct_cost=checks[str(max(check_intervals))] or np.nan,
               max_residual=tr.max_residual, x=tr.state(ss), costate=tr.costate_at(ss),
               u=tr.control(ss), found_by=tr.extra["found_by"])
    return entry, row


def _fill_winding(args):
    """``--resume``: the missing times of one winding, continued from its stored extremals
    (the nearest shorter one started late, else the nearest longer one squeezed), or
    searched where that fails (run in a worker process)."""
    params_dict, winding, missing, library_path, check_intervals = args
    params = PendulumParams.from_dict(params_dict)
    winding = tuple(winding)
    label = format_winding(winding)

    def log(text):
        print(f"[{label}] {text}", file=sys.stderr, flush=True)

    lib = ExtremalLibrary.load(library_path)
    stored = {float(lib.tf[i]): lib.trajectory(i) for i in lib.indices(winding)}
    entries, rows = [], []
    for tf in missing:
        t0 = time.perf_counter()
        shorter = [t for t in stored if t < tf]
        longer = [t for t in stored if t > tf]
        found = None
        for seed_tf in ([max(shorter)] if shorter else []) + ([min(longer)] if longer else []):
            found = _continue(stored[seed_tf], tf, params, winding)
            if found is not None:
                found.extra["found_by"] = f"continuation from {seed_tf:g} s (resumed)"
                break
        if found is None:
            found = _search(tf, params, winding, log)
        if found is not None:
            stored[tf] = found
        entry, row = _checked_entry(tf, found, params, winding, check_intervals, log)
        entry["pipeline"] = None
        entry["seconds"] = time.perf_counter() - t0
        entry.pop("check_seconds")
        log(f"t_f = {tf:g} s (resumed): {entry.get('J', entry.get('error'))}")
        entries.append(entry)
        if row is not None:
            rows.append(row)
    return entries, rows


def summarise(entries, params: PendulumParams) -> dict:
    """Envelope over windings and what the pendulum file's limits allow."""
    tfs = sorted({e["tf"] for e in entries})
    limit, track = params.force_limit, params.track_half_length
    envelope, shortest = [], None
    for tf in tfs:
        solved = [e for e in entries if e["tf"] == tf and "J" in e]
        within = [e for e in solved if e["max_force"] <= limit and e["cart_excursion"] <= track]
        best = min(solved, key=lambda e: e["J"]) if solved else None
        best_within = min(within, key=lambda e: e["J"]) if within else None
        envelope.append({
            "tf": tf,
            "J": None if best is None else best["J"],
            "winding": None if best is None else best["winding"],
            "J_within_limits": None if best_within is None else best_within["J"],
            "winding_within_limits": None if best_within is None else best_within["winding"],
            "max_force_within_limits": None if best_within is None else best_within["max_force"],
        })
        if shortest is None and within:
            shortest = tf
    jahn = next((e for e in envelope if abs(e["tf"] - JAHN_TF) < 1e-9), None)
    return {"force_limit": limit, "track_half_length": track,
            "shortest_tf_within_limits": shortest, "envelope": envelope,
            "jahn_tf": JAHN_TF, "jahn_tf_entry": jahn}


def plot(entries, summary, path):
    tfs = [e["tf"] for e in summary["envelope"]]
    per_winding = {}
    for e in entries:
        per_winding.setdefault(format_winding(e["winding"]), {})[e["tf"]] = e.get("J", np.nan)
    curves = {k: [v.get(tf, np.nan) for tf in tfs] for k, v in per_winding.items()}
    costs = [np.nan if e["J"] is None else e["J"] for e in summary["envelope"]]
    return plot_effort_curve(tfs, costs, path, per_winding=curves)


def _write_library(path, extremals, tfs, params, command):
    arrays = {k: np.array([x[k] for x in extremals]) for k in
              ("tf", "winding", "cost", "direct_cost", "max_residual", "x", "costate", "u")}
    meta = {"format": FORMAT_NAME, "format_version": FORMAT_VERSION,
            "params": params.to_dict(), "grid": list(tfs),
            "windings": [list(w) for w in canonical_windings(params.n_links)],
            "samples": SAMPLES, "found_by": [x["found_by"] for x in extremals],
            "command": command}
    print("library:", ExtremalLibrary(arrays, meta).save(path))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tfs", default=",".join(f"{t:g}" for t in DEFAULT_TFS),
                        help="comma-separated swing-up times (s), increasing")
    parser.add_argument("--anchor", type=float, default=ANCHOR,
                        help="the time of the multi-start search (one of --tfs)")
    parser.add_argument("--check-intervals", default="100,200",
                        help="direct cross-check mesh sizes (default 100,200)")
    parser.add_argument("--jobs", type=int, default=1, help="worker processes (windings)")
    parser.add_argument("--json", default="benchmarks/results/tip_swingups.json")
    parser.add_argument("--plot", default="docs/swingup/tip_effort_curve.png")
    parser.add_argument("--library", default=None,
                        help="also write the extremals as an extremal library (.npz)")
    parser.add_argument("--summarise-only", action="store_true",
                        help="recompute summary and plot from --json without solving")
    parser.add_argument("--resume", action="store_true",
                        help="keep the entries of --json and --library, solve only the times "
                             "of --tfs they lack")
    args = parser.parse_args(argv)
    params = load_pendulum("tip")
    command = "python benchmarks/tip_swingups.py " + " ".join(
        sys.argv[1:] if argv is None else argv)
    if args.summarise_only:
        data = json.loads(Path(args.json).read_text())
        entries = data["entries"]
        solved_for = PendulumParams.from_dict(data["params"])
        if solved_for != params:
            # The swing-up problem has no force or track constraint, so a change of either
            # limit in tip.yaml leaves every extremal as it is: only the summary and the
            # model the library says it was built for are brought up to date.
            limits = {"force_limit", "track_half_length"}
            old, new = solved_for.to_dict(), params.to_dict()
            if any(old[k] != new[k] for k in old if k not in limits):
                parser.error("the pendulum's dynamics changed since the run: solve again")
            data["params"] = new
            data.setdefault("commands", [data["command"]]).append(command)
            if args.library:
                lib = ExtremalLibrary.load(args.library)
                lib.metadata["params"] = new
                print("library:", lib.save(args.library))
    elif args.resume:
        if not args.library:
            parser.error("--resume needs the --library of the run it resumes")
        data = json.loads(Path(args.json).read_text())
        lib = ExtremalLibrary.load(args.library)
        tfs = sorted(float(v) for v in args.tfs.split(","))
        checks = data["check_intervals"]
        solved = {(e["tf"], tuple(e["winding"])) for e in data["entries"] if "J" in e}
        tasks = []
        for w in canonical_windings(params.n_links):
            missing = [tf for tf in tfs if (tf, w) not in solved]
            if missing:
                tasks.append((params.to_dict(), w, missing, args.library, checks))
        t0 = time.perf_counter()
        if args.jobs > 1 and len(tasks) > 1:
            import multiprocessing

            with multiprocessing.get_context("spawn").Pool(min(args.jobs, len(tasks))) as pool:
                parts = pool.map(_fill_winding, tasks, chunksize=1)
        else:
            parts = [_fill_winding(t) for t in tasks]
        new = {(e["tf"], tuple(e["winding"])): e for part, _ in parts for e in part}
        entries = [e for e in data["entries"] if (e["tf"], tuple(e["winding"])) not in new]
        entries = sorted(entries + list(new.values()), key=lambda e: (e["winding"], e["tf"]))
        old_rows = [dict(tf=float(lib.tf[i]), winding=[int(v) for v in lib.winding[i]],
                         cost=float(lib.cost[i]), direct_cost=float(lib.direct_cost[i]),
                         max_residual=float(lib.max_residual[i]), x=lib.x[i],
                         costate=lib.costate[i], u=lib.u[i],
                         found_by=lib.metadata["found_by"][i]) for i in range(lib.tf.size)]
        extremals = sorted(old_rows + [r for _, part in parts for r in part],
                           key=lambda r: (r["winding"], r["tf"]))
        data.update({"entries": entries, "tfs": sorted({*data.get("tfs", []), *tfs}),
                     "commands": data.get("commands", [data["command"]]) + [command],
                     "resume_seconds": time.perf_counter() - t0})
        _write_library(args.library, extremals, sorted({e["tf"] for e in entries}), params,
                       " && ".join(data["commands"]))
    else:
        tfs = sorted(float(v) for v in args.tfs.split(","))
        if args.anchor not in tfs:
            parser.error(f"--anchor {args.anchor} is not one of --tfs")
        checks = [int(v) for v in args.check_intervals.split(",")]
        tasks = [(params.to_dict(), w, tfs, args.anchor, checks)
                 for w in canonical_windings(params.n_links)]
        t0 = time.perf_counter()
        if args.jobs > 1:
            import multiprocessing

            with multiprocessing.get_context("spawn").Pool(min(args.jobs, len(tasks))) as pool:
                parts = pool.map(_winding_entries, tasks, chunksize=1)
        else:
            parts = [_winding_entries(t) for t in tasks]
        entries = [e for part, _ in parts for e in part]
        extremals = [x for _, part in parts for x in part]
        data = {"pendulum": "tip", "params": params.to_dict(), "command": command,
                "anchor": args.anchor, "search_intervals": SEARCH_INTERVALS,
                "check_intervals": checks, "seconds": time.perf_counter() - t0,
                "entries": entries}
        if args.library:
            _write_library(args.library, extremals, tfs, params, command)
    data["summary"] = summarise(entries, params)
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(data, indent=2) + "\n")
    print("plot:", plot(entries, data["summary"], args.plot))
    for e in sorted(entries, key=lambda e: (e["winding"], e["tf"])):
        if "J" not in e:
            print(f"{format_winding(e['winding']):>9} t_f {e['tf']:4g}: {e['error']}")
            continue
        checks = ", ".join(f"{k}: {v:.4f}" if v is not None else f"{k}: failed"
                           for k, v in e["J_direct"].items())
        print(f"{format_winding(e['winding']):>9} t_f {e['tf']:4g}: J {e['J']:9.3f} "
              f"(direct {checks}), peak {e['max_force']:6.1f} N, cart range "
              f"{e['cart_range']:.3f} m (|x| <= {e['cart_excursion']:.3f}), {e['found_by']}, "
              f"{e['seconds']:.1f} s")
        if e["pipeline"] is not None:
            print(f"{'':>9} pipeline solve(): J {e['pipeline']['J']} in "
                  f"{e['pipeline']['seconds']:.1f} s")
    s = data["summary"]
    print(f"force limit {s['force_limit']:g} N, track +-{s['track_half_length']:g} m: shortest "
          f"t_f within both {s['shortest_tf_within_limits']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
