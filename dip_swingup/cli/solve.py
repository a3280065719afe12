"""``dip-swingup solve`` and ``dip-swingup sweep``: the minimum-effort swing-up."""

from __future__ import annotations

import sys
import warnings

from dip_swingup.cli._common import PENDULUM_HELP, fail, write_json


def _add_solve_parser(sub):
    p = sub.add_parser("solve", help="minimum-effort swing-up for one time t_f (indirect method)")
    p.add_argument("--tf", type=float, default=2.2, help="swing-up time in s (default 2.2)")
    p.add_argument("--pendulum", metavar="NAME|FILE", help=PENDULUM_HELP)
    p.add_argument("--out", metavar="NPZ", help="save the optimal trajectory (NPZ + JSON metadata)")
    p.add_argument("--json", metavar="FILE", help="write the summary as JSON")
    p.add_argument("--plots", metavar="DIR", help="write the paper's Figs. 3-9 as PNG files")
    p.add_argument("--winding", default="best",
                   help="end state th_i(t_f) = pi w_i: comma-separated odd integers, e.g. 1,1 "
                        "(the paper's) or 1,-1 (--winding=-1,1 when it starts with a minus); "
                        "default 'best', the cheapest of every |w_i| = 1")
    # Resolved to controllers.optimal.swingup.DEFAULT_STARTS when run (importing it here would
    # load CasADi for every subcommand).
    p.add_argument("--starts", default=None,
                   help="comma-separated starts (default: all of swingup.DEFAULT_STARTS: "
                        "library, transfer, inversion, monotone, preswing, counterswing, delayed)")
    p.add_argument("--time-limit", type=float, default=None, metavar="S",
                   help="time budget in s (default swingup.DEFAULT_TIME_LIMIT, 300): when it "
                        "runs out, the cheapest extremal found so far, with a warning")
    p.add_argument("--jobs", type=int, default=2,
                   help="processes for the windings of a pendulum no stored extremals apply "
                        "to, each a search of seconds (default 2; the answer does not depend "
                        "on it)")
    return p


class _Progress:
    """The winding, step and best J so far on one live line of stderr (a terminal only)."""

    def __init__(self):
        from tqdm import tqdm

        self.bar = tqdm(bar_format="{desc} [{elapsed}]", file=sys.stderr, leave=False)

    def __call__(self, winding, step, best):
        best = "none yet" if best is None else f"{best:.4f}"
        self.bar.set_description_str(f"winding {winding}: {step} (best J {best})")

    def close(self):
        self.bar.close()


def _run_solve(args) -> int:
    import numpy as np

    from controllers.errors import SolverDidNotConverge
    from controllers.optimal.replan import DEFAULT_CART_FRACTION
    from controllers.optimal.swingup import DEFAULT_STARTS, DEFAULT_TIME_LIMIT, report
    from dip_env.model import resolve_pendulum

    time_limit = DEFAULT_TIME_LIMIT if args.time_limit is None else args.time_limit
    if not time_limit > 0:
        return fail("solve", f"--time-limit must be positive, got {args.time_limit}")
    progress = _Progress() if sys.stderr.isatty() else None
    try:
        params = resolve_pendulum(args.pendulum)
        text = ",".join(DEFAULT_STARTS) if args.starts is None else args.starts
        starts = [s.strip() for s in text.split(",") if s.strip()]
        # A warning (a time limit that ran out, an extremal above the stored bound) is one
        # line, as the errors are.
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", RuntimeWarning)
            summary, optimum, inversion, _ = report(args.tf, params, winding=args.winding,
                                                    starts=starts, time_limit=time_limit,
                                                    progress=progress, jobs=args.jobs)
    except (SolverDidNotConverge, ValueError, TypeError) as exc:
        return fail("solve", exc)
    finally:
        if progress is not None:
            progress.close()
    for warning in caught:
        print(f"dip-swingup solve: warning: {warning.message}", file=sys.stderr)
    winding = ",".join(str(v) for v in summary["winding"])
    beyond = optimum.extra.get("beyond", "the library's range")
    what = ("optimal extremal" if optimum.method != "delayed" else
            f"the extremal for {optimum.extra['delayed_from']:g} s started late (beyond {beyond})")
    print(f"t_f = {summary['tf']:g} s, winding {winding}, {what} from the "
          f"'{summary['start']}' start ({summary['solve_seconds']:.2f} s, "
          f"{summary['mesh_nodes']} nodes, residual {summary['max_residual']:.1e})")
    for key, result in summary["windings"].items():
        print(f"  winding {key}: " + (f"J = {result['J']:.4f} N^2 s ({result['start']} start)"
                                      if "J" in result else _winding_failure(result["error"],
                                                                             args.json)))
    if inversion is None:
        print(f"  inversion-based (winding {winding}): did not converge "
              f"({summary['inversion_error']})")
    else:
        print(f"  p_inversion (winding {winding}) = "
              + ", ".join(f"{v:.4f}" for v in summary["p_inversion"]))
    j_inv = "n/a" if inversion is None else f"{summary['J_inversion']:.2f}"
    print(f"  J: inversion {j_inv}, optimal {summary['J_optimal']:.4f}, "
          f"direct ({summary['direct_intervals']} intervals, seeded from the optimum) "
          f"{summary['J_direct']:.4f} N^2 s (relative descent {summary['direct_descent']:.1e})")
    if inversion is not None:
        print(f"  cart range: inversion {summary['cart_range_inversion']:.3f} m, "
              f"optimal {summary['cart_range_optimal']:.3f} m")
        print(f"  peak force: inversion {summary['max_force_inversion']:.1f} N, "
              f"optimal {summary['max_force_optimal']:.1f} N")
    else:
        print(f"  cart range: optimal {summary['cart_range_optimal']:.3f} m")
        print(f"  peak force: optimal {summary['max_force_optimal']:.1f} N")
    reach = float(np.abs(np.asarray(optimum.x)[:, 0]).max())
    bound = DEFAULT_CART_FRACTION * params.track_half_length
    if reach > bound:
        where = ("off the" if reach > params.track_half_length
                 else f"past {DEFAULT_CART_FRACTION:.0%} of the")
        print(f"  the cart reaches {reach:.3f} m, {where} +-{params.track_half_length:g} m "
              f"track: `track` and `robustness` track the cheapest swing-up within "
              f"+-{bound:.3g} m instead")
    if args.out:
        print(f"trajectory: {optimum.save(args.out)}")
    if args.plots:
        from controllers.optimal.plots import plot_swingup

        pair = [(inversion, "inversion-based"), (optimum, "optimal (indirect)")]
        pair = [(tr, label) for tr, label in pair if tr is not None]
        files = plot_swingup([tr for tr, _ in pair], args.plots,
                             labels=[label for _, label in pair])
        print(f"plots: {len(files)} files in {args.plots}")
    if args.json:
        write_json(args.json, summary)
    return 0


def _winding_failure(error: str, json_file) -> str:
    """A failed winding's clause of the summary: the pipeline's message names every start's
    outcome, hundreds of characters for a pendulum with no library, so it is left to the
    JSON summary."""
    lead = "no start converged"
    if not error.startswith(lead):
        return f"failed ({error})"
    where = f"in {json_file}" if json_file else "with --json FILE"
    return f"failed ({lead}; each start's outcome {where})"


def _add_sweep_parser(sub):
    p = sub.add_parser("sweep", help="effort-time curve J*(t_f) per winding and its envelope")
    p.add_argument("--tf-min", type=float, default=1.5, help="shortest t_f in s (default 1.5)")
    p.add_argument("--tf-max", type=float, default=6.0, help="longest t_f in s (default 6.0)")
    p.add_argument("--num", type=int, default=46, help="number of times (default 46)")
    p.add_argument("--pendulum", metavar="NAME|FILE", help=PENDULUM_HELP)
    p.add_argument("--winding", default="best",
                   help="as for solve: 'best' (default: every |w_i| = 1, each drawn) or one")
    p.add_argument("--json", metavar="FILE", help="write the curve as JSON")
    p.add_argument("--plots", metavar="DIR", help="write effort_curve.png there")
    return p


def _run_sweep(args) -> int:
    import numpy as np

    from controllers.errors import SolverDidNotConverge
    from controllers.optimal.swingup import sweep
    from dip_env.model import resolve_pendulum

    if args.num < 1:
        return fail("sweep", f"--num must be positive, got {args.num}")
    if not 0 < args.tf_min <= args.tf_max:
        return fail("sweep", f"need 0 < --tf-min <= --tf-max, got {args.tf_min}, {args.tf_max}")
    try:
        params = resolve_pendulum(args.pendulum)
    except ValueError as exc:
        return fail("sweep", exc)
    tfs = np.linspace(args.tf_min, args.tf_max, args.num)
    rows = []

    def progress(tf, result):
        if isinstance(result, SolverDidNotConverge):
            rows.append({"tf": tf, "J_optimal": None, "error": str(result)})
            print(f"  t_f = {tf:.3f} s: FAILED ({result})")
            return
        inv = result.extra.get("inversion", {})
        winding = ",".join(str(v) for v in result.extra["winding"])
        per = {k: v.get("J") for k, v in result.extra["windings"].items()}
        rows.append({"tf": tf, "J_optimal": result.cost, "winding": result.extra["winding"],
                     "J_windings": per, "start": result.extra["start"],
                     "J_inversion": inv.get("cost"), "cart_range": result.cart_range,
                     "max_force": result.max_force,
                     "solve_seconds": result.settings["solve_seconds"]})
        print(f"  t_f = {tf:.3f} s: J* = {result.cost:.4f} N^2 s (winding {winding}, "
              f"{result.extra['start']}), cart range {result.cart_range:.3f} m, peak "
              f"{result.max_force:.1f} N; " + ", ".join(
                  f"{k}: {'failed' if v is None else f'{v:.4f}'}" for k, v in per.items()))

    try:
        sweep(tfs, params, winding=args.winding, progress=progress)
    except ValueError as exc:
        return fail("sweep", exc)
    failed = [r["tf"] for r in rows if r["J_optimal"] is None]
    if args.plots:
        from pathlib import Path

        from controllers.optimal.plots import plot_effort_curve

        labels = list(dict.fromkeys(k for r in rows for k in r.get("J_windings", {})))
        per_winding = {k: [np.nan if r.get("J_windings", {}).get(k) is None
                           else r["J_windings"][k] for r in rows] for k in labels}
        inversion = [np.nan if r.get("J_inversion") is None else r["J_inversion"] for r in rows]
        points = [(2.2, 70.15, "paper, t_f = 2.2 s (70.15)")]
        at_2_2 = [r for r in rows if abs(r["tf"] - 2.2) < 1e-9 and r["J_optimal"] is not None]
        if at_2_2:
            points.append((2.2, at_2_2[0]["J_optimal"],
                           f"ours, t_f = 2.2 s ({at_2_2[0]['J_optimal']:.2f})"))
        path = plot_effort_curve(
            [r["tf"] for r in rows], [np.nan if r["J_optimal"] is None else r["J_optimal"]
                                      for r in rows],
            Path(args.plots) / "effort_curve.png",
            inversion_costs=inversion if np.any(np.isfinite(inversion)) else None,
            per_winding=per_winding if len(per_winding) > 1 else None, points=points)
        print(f"plot: {path}")
    if args.json:
        write_json(args.json, {"points": rows})
    if failed:
        print(f"dip-swingup sweep: no extremal found for t_f = {failed}", file=sys.stderr)
        return 2
    return 0


def _add_library_parser(sub):
    p = sub.add_parser("library", help="build the extremal library of a pendulum (the offline "
                                       "search behind the shipped ones), for solve to start from")
    p.add_argument("--pendulum", metavar="NAME|FILE", required=True, help=PENDULUM_HELP)
    p.add_argument("--tf-min", type=float, default=1.5, help="shortest t_f in s (default 1.5)")
    p.add_argument("--tf-max", type=float, default=6.0, help="longest t_f in s (default 6.0)")
    p.add_argument("--step", type=float, default=0.1, help="grid step in s (default 0.1)")
    p.add_argument("--jobs", type=int, default=1,
                   help="worker processes, one winding each (default 1)")
    p.add_argument("--out", metavar="NPZ",
                   help="where to write it (default: the cache, where solve looks for it: "
                        "controllers.optimal.library.user_library_path)")
    p.add_argument("--search", choices=("solve", "multistart"), default="solve",
                   help="each time's first extremal: what solve finds (the shipped pendulum's "
                        "extremals carried over, and the cold starts; the default) or the "
                        "shipped libraries' multi-start search (tens of times slower)")
    return p


def _run_library(args) -> int:
    from controllers.optimal.library import shipped_library, user_library_path
    from controllers.optimal.library_build import build_library, time_grid
    from controllers.optimal.winding import format_winding
    from dip_env.model import resolve_pendulum

    if args.jobs < 1:
        return fail("library", f"--jobs must be at least 1, got {args.jobs}")
    if not (0 < args.tf_min <= args.tf_max and args.step > 0):
        return fail("library", f"need 0 < --tf-min <= --tf-max and --step > 0, got "
                               f"{args.tf_min}, {args.tf_max}, {args.step}")
    try:
        params = resolve_pendulum(args.pendulum)
    except ValueError as exc:
        return fail("library", exc)
    if args.out is None and shipped_library(params) is not None:
        return fail("library", f"{args.pendulum} has a shipped library, which solve uses; give "
                               f"--out to build another")
    grid = time_grid(args.tf_min, args.tf_max, args.step)
    out = args.out or str(user_library_path(params))
    print(f"building the library of {args.pendulum} ({params.n_links} links) over "
          f"{grid[0]:g}-{grid[-1]:g} s in {grid.size} times, {args.jobs} worker(s); "
          f"progress on stderr", flush=True)
    lib = build_library(params, grid=grid, jobs=args.jobs, search=args.search,
                        command="dip-swingup library " + " ".join(
                            f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items()
                            if k not in ("command",) and v is not None))
    path = lib.save(out)
    print(f"{path}: {lib.tf.size} extremals in {lib.metadata['build_seconds']:.0f} s")
    for w in lib.windings:
        idx = lib.indices(w)
        cheapest = min(idx, key=lambda i: lib.cost[i])
        print(f"  winding {format_winding(w)}: {idx.size} extremals, J*({lib.tf[cheapest]:g}) = "
              f"{lib.cost[cheapest]:.4f} N^2 s the cheapest")
    return 0
