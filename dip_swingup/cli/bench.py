"""``dip-swingup track`` and ``dip-swingup robustness``: one tracked episode, and the seeded benchmark."""

from __future__ import annotations

import json

from dip_swingup.cli._common import (PENDULUM_HELP, REFERENCE_WINDING_HELP,
                                     add_imperfections_option, fail, with_options, write_json)


def _add_track_parser(sub):
    p = sub.add_parser("track", help="solve the swing-up, track it in MuJoCo with TVLQR, summarise")
    p.add_argument("--scenario", default="nominal",
                   help="shipped scenario name (nominal, realistic, hard) or a JSON/YAML file")
    p.add_argument("--pendulum", metavar="NAME|FILE",
                   help=PENDULUM_HELP + " (default: the scenario's)")
    add_imperfections_option(p)
    p.add_argument("--winding", metavar="robust|best|W1,W2,..", help=REFERENCE_WINDING_HELP)
    p.add_argument("--controller", default="tvlqr",
                   help="a name from `dip-swingup controllers` (default tvlqr)")
    p.add_argument("--seed", type=int, default=0, help="episode seed (default 0)")
    p.add_argument("--video", metavar="MP4", help="write a video of the episode")
    p.add_argument("--json", metavar="FILE", help="write the summary as JSON")
    p.add_argument("--plots", metavar="DIR", help="write reference-vs-actual plots here")
    return p


def _chosen_winding(scenario: dict) -> dict:
    """The scenario with ``winding: robust`` resolved, the choice and its figures printed."""
    if scenario["winding"] != "robust":
        return scenario
    from dip_swingup.catalog import resolve_winding, winding_choice

    print(winding_choice(scenario).summary(), flush=True)  # cached: resolving reuses it
    return resolve_winding(scenario)


def _run_track(args) -> int:
    import time

    from controllers.errors import SolverDidNotConverge
    from dip_env.protocols import ReportsDiagnostics
    from dip_env.bench import load_scenario, run_trial
    from dip_swingup.catalog import controller_reference, make_controller

    start = time.perf_counter()
    try:
        scenario = _chosen_winding(with_options(load_scenario(args.scenario), args))
        controller = make_controller(args.controller, scenario)
        reference = controller_reference(args.controller, scenario)
    except (SolverDidNotConverge, ValueError, ImportError) as exc:
        return fail("track", exc)
    design_seconds = time.perf_counter() - start
    record, frames = [], ([] if args.video else None)
    result = run_trial(controller, scenario, args.seed, 0, record=record, frames=frames)
    summary = {
        "scenario": scenario["name"],
        "pendulum": scenario["pendulum"]["name"],
        "winding": scenario["winding"],
        "controller": args.controller,
        "seed": args.seed,
        "success": result.success,
        "terminated": result.terminated,
        "final_angle_error_rad": result.final_angle_error,
        "J_applied": result.effort,
        "max_force": result.max_force,
        "swing_up_time": result.swing_up_time,
        "residual_rms_rad": result.residual_rms,
        "solve_and_design_seconds": design_seconds,
    }
    held = reference.extra.get("held_on_track") if reference is not None else None
    if reference is not None:
        summary["J_reference"] = reference.cost
        summary["reference_method"] = reference.method
        if held is not None:
            summary["reference_held_on_track"] = held
    if isinstance(controller, ReportsDiagnostics):
        summary["diagnostics"] = controller.diagnostics()
    print(f"{args.controller} on '{scenario['name']}' with pendulum "
          f"'{scenario['pendulum']['name']}' (seed {args.seed}): "
          f"{'SUCCESS' if result.success else 'FAILURE'}")
    print(f"  final angle error {result.final_angle_error:.2e} rad, residual "
          f"{result.residual_rms:.2e} rad, "
          f"J of applied force {result.effort:.2f} N^2 s"
          + (f" (reference {reference.cost:.2f})" if reference is not None else "")
          + f", peak force {result.max_force:.1f} N")
    if held is not None:
        print(f"  reference held within +-{held['cart_limit']:.3g} m of the "
              f"+-{scenario['pendulum']['track_half_length']:g} m track: the extremal "
              f"reaches {held['reach']:.3f} m, J {held['cost']:.2f} -> {reference.cost:.2f} N^2 s")
    diagnostics = summary.get("diagnostics", {})
    if "switch_time" in diagnostics:
        took = diagnostics["replan_seconds"]
        print(f"  at {diagnostics['switch_time']:.2f} s: {diagnostics['event']}"
              + (f" (identification and re-plan took {took:.3f} s)" if took is not None else ""))
    if args.json:
        write_json(args.json, summary)
    if args.plots and reference is not None:
        from pathlib import Path

        from dip_env.plots import plot_tracking

        from controllers.tracking.adaptive import ReplanningTVLQRController

        replan = None
        if isinstance(controller, ReplanningTVLQRController) and controller.plan is not None:
            replan = (diagnostics["switch_time"], controller.plan)
        out = Path(args.plots) / f"track_{scenario['name']}_{args.controller}.png"
        plot_tracking(record, reference, out,
                      title=f"{args.controller} on {scenario['name']} (seed {args.seed})",
                      replan=replan)
        print(f"  plot: {out}")
    if args.video:
        from dip_env.video import write_mp4

        write_mp4(frames, args.video, fps=50)
        print(f"  video: {args.video}")
    return 0


# --- robustness -----------------------------------------------------------------------
def _add_robustness_parser(sub):
    p = sub.add_parser("robustness", help="seeded success rates under model error and disturbances")
    what = p.add_mutually_exclusive_group()
    what.add_argument("--scenario", help="scenario name or file (default: realistic)")
    what.add_argument("--criteria", help="comma-separated criteria to sweep, or 'all'")
    p.add_argument("--pendulum", metavar="NAME|FILE",
                   help=PENDULUM_HELP + " (default: the scenario's; for --criteria, dip)")
    add_imperfections_option(p)
    p.add_argument("--winding", metavar="robust|best|W1,W2,..", help=REFERENCE_WINDING_HELP)
    p.add_argument("--trials", type=int, default=20, help="trials per scenario or level (default 20)")
    p.add_argument("--controllers", default="tvlqr,feedforward,tvlqr-inversion",
                   help="comma-separated controller names")
    p.add_argument("--seed", type=int, default=0, help="run seed (default 0)")
    p.add_argument("--jobs", type=int, default=2,
                   help="parallel workers on this machine (joblib loky; default 2)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="run the trials on a Dask distributed cluster instead (the 'cluster' "
                        "extra); the results are those of a local run")
    p.add_argument("--realtime", action="store_true",
                   help="run each re-plan on a thread in wall-clock time, as on a rig, and use "
                        "it at the first control period after it finished (default: at once, "
                        "used at its lead, the same on any computer; late ones are counted "
                        "either way). Use --jobs 1 for an idle machine's figures")
    p.add_argument("--json", metavar="FILE", help="write the results as JSON")
    p.add_argument("--merge", metavar="FILE",
                   help="add the controllers of an earlier result file of the same run "
                        "(scenario or criteria, seed, trials) to this one")
    p.add_argument("--plots", metavar="DIR", help="write the success-rate plot here (sweeps)")
    return p


def _run_robustness(args) -> int:
    from contextlib import ExitStack
    from pathlib import Path

    from tqdm import tqdm

    from controllers.errors import SolverDidNotConverge
    from dip_env.bench import (check_results_schema, load_scenario, merge_results, run_scenario,
                               run_sweep, summary_lines)
    from dip_swingup.catalog import ControllerUnavailable, controller_names, make_controller

    names = [c.strip() for c in args.controllers.split(",") if c.strip()]
    known = controller_names()
    bad = [c for c in names if c not in known and ":" not in c]
    if bad or not names:
        return fail("robustness", f"unknown controllers {bad}; known: {list(known)}, or a "
                                  f"controller of your own as module:attribute")
    if args.trials < 1:
        return fail("robustness", "--trials must be at least 1")
    if args.realtime and args.criteria:
        return fail("robustness", "--realtime runs one scenario (--scenario), not --criteria")
    earlier = None
    # A controller that cannot be built for a scenario gets a row that says why; a missing
    # extra or a bad argument stops the command before the first trial.
    run = dict(trials=args.trials, seed=args.seed, n_jobs=args.jobs, scheduler=args.scheduler,
               unavailable=(ControllerUnavailable, SolverDidNotConverge))
    try:
        if args.criteria:
            # One reference for every level of the sweep, chosen on its base.
            base = _chosen_winding(with_options(load_scenario("nominal"), args))
        else:
            scenario = _chosen_winding(with_options(load_scenario(args.scenario or "realistic"),
                                                    args))
        if args.merge:
            try:
                earlier = json.loads(Path(args.merge).read_text())
            except (OSError, ValueError) as exc:
                raise ValueError(f"cannot read --merge file: {exc}") from exc
            check_results_schema(earlier, f"--merge file {args.merge}")
        with ExitStack() as bars:
            def progress(total):
                desc = "sweep" if args.criteria else scenario["name"]
                return bars.enter_context(tqdm(total=total, unit="run", desc=desc)).update

            if args.criteria:
                criteria = (None if args.criteria == "all"
                            else [c.strip() for c in args.criteria.split(",") if c.strip()])
                out = run_sweep(names, make_controller, base, criteria, progress=progress,
                                scaled=args.imperfections == "scaled", **run)
            else:
                out = run_scenario(names, make_controller, scenario, progress=progress,
                                   realtime=args.realtime, **run)
        if earlier is not None:
            try:
                out = merge_results(earlier, out)
            except (ValueError, KeyError, TypeError) as exc:
                raise ValueError(f"cannot merge {args.merge}: {exc}") from exc
    except (SolverDidNotConverge, ValueError, ImportError, ConnectionError) as exc:
        return fail("robustness", exc)

    for line in summary_lines(out):
        print(line)
    if "criteria" in out and args.plots:
        from dip_env.plots import plot_robustness

        path = Path(args.plots) / "robustness.png"
        plot_robustness(out, path)
        print(f"plot: {path}")
    if args.json:
        write_json(args.json, out)
    return 0
