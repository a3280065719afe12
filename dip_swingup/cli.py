"""The ``dip-swingup`` command line: thin wrappers over the package's functions.

Each subcommand has an ``_add_<name>_parser(subparsers)`` that declares its
arguments and a ``_run_<name>(args) -> int`` that does the work and returns the
exit code. Heavy imports happen inside the runners so ``dip-swingup --help`` is
quick.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

__all__ = ["main"]


# --- info -----------------------------------------------------------------------------
_REFERENCE_WINDING_HELP = ("the reference's upright end state: best (the cheapest), paper (every "
                           "link at pi, as the paper's method finds it) or a pinned winding such "
                           "as 1,-1, written --winding=-1,1 when it starts with a minus "
                           "(default: the scenario's; best unless it says)")


def _with_options(scenario: dict, args) -> dict:
    """The scenario with the pendulum and the reference winding the command line asks for."""
    from dip_env.robustness import validate_scenario, with_pendulum

    scenario = with_pendulum(scenario, args.pendulum)
    if args.winding is None:
        return scenario
    text = args.winding.strip()
    try:
        winding = text if text in ("paper", "best") else [int(w) for w in text.split(",")]
    except ValueError as exc:
        raise ValueError(f"--winding must be 'paper', 'best' or comma-separated odd integers, "
                         f"got {args.winding!r}") from exc
    return validate_scenario({**scenario, "winding": winding})


_PENDULUM_HELP = ("the pendulum: a shipped name (dip, the default; tip) or a YAML/JSON "
                  "parameter file")


def _add_info_parser(sub):
    p = sub.add_parser("info", help="print the model parameters and environment settings")
    which = p.add_mutually_exclusive_group()
    which.add_argument("--pendulum", metavar="NAME|FILE", help=_PENDULUM_HELP)
    which.add_argument("--links", type=int,
                       help="an example N-link chain built from the paper's links")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    return p


def _run_info(args) -> int:
    import gymnasium as gym

    import dip_env  # noqa: F401  (registers the environment)
    from dip_env.model import PendulumParams, resolve_pendulum

    try:
        params = (PendulumParams.chain(args.links) if args.links is not None
                  else resolve_pendulum(args.pendulum))
    except ValueError as exc:
        return _fail("info", f"--links: {exc}" if args.links is not None else exc)
    env = gym.make("DIPSwingUp-v0", pendulum=params)
    try:
        base = env.unwrapped
        settings = {
            "env_id": env.spec.id,
            "control_period_s": base.dt,
            "physics_timestep_s": float(base.model.opt.timestep),
            "integrator": "RK4",
            "max_episode_steps": env.spec.max_episode_steps,
            "observation_shape": list(env.observation_space.shape),
            "action_low_N": float(env.action_space.low[0]),
            "action_high_N": float(env.action_space.high[0]),
        }
    finally:
        env.close()
    info = {"params": params.to_dict(), "symbols": params.symbols(), "env": settings}
    if args.json:
        print(json.dumps(_strict_json(info), indent=2, allow_nan=False))
        return 0
    print(f"Cart with {params.n_links} pendulum links (absolute angles from the downward vertical)")
    units = {"M": "kg", "m": "kg", "a": "m", "l": "m", "I": "kg m^2", "c": "N m s/rad"}
    for key, value in params.symbols().items():
        print(f"  {key:>3} = {value:g} {units[key[0]]}")
    print(f"  g = {params.gravity:g} m/s^2, |u| <= {params.force_limit:g} N, "
          f"|x| <= {params.track_half_length:g} m")
    print("Environment:")
    for key, value in settings.items():
        print(f"  {key}: {value}")
    return 0


# --- controllers ----------------------------------------------------------------------
def _add_controllers_parser(sub):
    p = sub.add_parser("controllers", help="list the benchmark's controllers: what each is, "
                                           "what it reads, which extra it needs")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    return p


def _run_controllers(args) -> int:
    from dip_swingup.catalog import CONTROLLERS

    if args.json:
        print(json.dumps([info.to_dict() for info in CONTROLLERS], indent=2))
        return 0
    for info in CONTROLLERS:
        reads = ", ".join(info.reads) if info.reads else "nothing (open loop)"
        extra = f"; needs the '{info.extra}' extra" if info.extra else ""
        print(f"{info.name:>16}: {info.summary}")
        print(f"{'':>16}  reads {reads}{extra}")
    return 0


# --- track ----------------------------------------------------------------------------
def _add_track_parser(sub):
    p = sub.add_parser("track", help="solve the swing-up, track it in MuJoCo with TVLQR, summarise")
    p.add_argument("--scenario", default="nominal",
                   help="shipped scenario name (nominal, realistic, hard) or a JSON/YAML file")
    p.add_argument("--pendulum", metavar="NAME|FILE",
                   help=_PENDULUM_HELP + " (default: the scenario's)")
    p.add_argument("--winding", metavar="best|W1,W2,..", help=_REFERENCE_WINDING_HELP)
    p.add_argument("--controller", default="tvlqr",
                   help="a name from `dip-swingup controllers` (default tvlqr)")
    p.add_argument("--seed", type=int, default=0, help="episode seed (default 0)")
    p.add_argument("--video", metavar="MP4", help="write a video of the episode")
    p.add_argument("--json", metavar="FILE", help="write the summary as JSON")
    p.add_argument("--plots", metavar="DIR", help="write reference-vs-actual plots here")
    return p


def _run_track(args) -> int:
    import time

    from controllers._bvp import SolverDidNotConverge
    from dip_env.protocols import ReportsDiagnostics
    from dip_env.robustness import load_scenario, run_trial
    from dip_swingup.catalog import controller_reference, make_controller

    start = time.perf_counter()
    try:
        scenario = _with_options(load_scenario(args.scenario), args)
        controller = make_controller(args.controller, scenario)
        reference = controller_reference(args.controller, scenario)
    except (SolverDidNotConverge, ValueError, ImportError) as exc:
        return _fail("track", exc)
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
    if reference is not None:
        summary["J_reference"] = reference.cost
        summary["reference_method"] = reference.method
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
    diagnostics = summary.get("diagnostics", {})
    if "switch_time" in diagnostics:
        took = diagnostics["replan_seconds"]
        print(f"  at {diagnostics['switch_time']:.2f} s: {diagnostics['event']}"
              + (f" (identification and re-plan took {took:.3f} s)" if took is not None else ""))
    if args.json:
        _write_json(args.json, summary)
    if args.plots and reference is not None:
        from pathlib import Path

        from dip_env.plots import plot_tracking

        from controllers.adaptive import ReplanningTVLQRController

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
                   help=_PENDULUM_HELP + " (default: the scenario's; for --criteria, dip)")
    p.add_argument("--winding", metavar="best|W1,W2,..", help=_REFERENCE_WINDING_HELP)
    p.add_argument("--trials", type=int, default=20, help="trials per scenario or level (default 20)")
    p.add_argument("--controllers", default="tvlqr,feedforward,tvlqr-inversion",
                   help="comma-separated controller names")
    p.add_argument("--seed", type=int, default=0, help="run seed (default 0)")
    p.add_argument("--jobs", type=int, default=2,
                   help="parallel workers on this machine (joblib loky; default 2)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="run the trials on a Dask distributed cluster instead (the 'cluster' "
                        "extra); the results are those of a local run")
    p.add_argument("--json", metavar="FILE", help="write the results as JSON")
    p.add_argument("--merge", metavar="FILE",
                   help="add the controllers of an earlier result file of the same run "
                        "(scenario or criteria, seed, trials) to this one")
    p.add_argument("--plots", metavar="DIR", help="write the success-rate plot here (sweeps)")
    return p


def _run_robustness(args) -> int:
    from pathlib import Path

    from tqdm import tqdm

    from controllers._bvp import SolverDidNotConverge
    from dip_env.batch import run_many
    from dip_env.robustness import (TIMED_RUNS, check_results_schema, criteria_for,
                                    criterion_scenarios, load_scenario, merge_results,
                                    scenario_params, summarise, summarise_timing, time_controller)
    from dip_swingup.catalog import CONTROLLER_NAMES, make_controller

    names = [c.strip() for c in args.controllers.split(",") if c.strip()]
    bad = [c for c in names if c not in CONTROLLER_NAMES]
    if bad or not names:
        return _fail("robustness", f"unknown controllers {bad}; known: {list(CONTROLLER_NAMES)}")
    if args.trials < 1:
        return _fail("robustness", "--trials must be at least 1")
    earlier = None
    try:
        if args.criteria:
            base = _with_options(load_scenario("nominal"), args)
            crit = (list(criteria_for(scenario_params(base).n_links)) if args.criteria == "all"
                    else [c.strip() for c in args.criteria.split(",") if c.strip()])
            plan = {c: criterion_scenarios(c, base) for c in crit}
        else:
            scenario = _with_options(load_scenario(args.scenario or "realistic"), args)
        if args.merge:
            try:
                earlier = json.loads(Path(args.merge).read_text())
            except (OSError, ValueError) as exc:
                raise ValueError(f"cannot read --merge file: {exc}") from exc
            check_results_schema(earlier, f"--merge file {args.merge}")

        # Every controller is built before the first trial runs, so that a missing extra or
        # a swing-up that cannot be solved stops the command at once; then every
        # (controller, scenario) pair goes to the workers at once, under one progress bar.
        if not args.criteria:
            pairs = [(name, None, scenario) for name in names]
        else:
            pairs = [(name, (crit, level), sc) for crit, levels in plan.items()
                     for name in names for level, sc in levels]
        jobs = [(make_controller(name, sc), sc) for name, _, sc in pairs]
        with tqdm(total=len(jobs) * args.trials, unit="run",
                  desc=scenario["name"] if not args.criteria else "sweep") as bar:
            if args.scheduler:
                from dip_env.cluster import run_many_on_cluster

                results = run_many_on_cluster(jobs, trials=args.trials, seed=args.seed,
                                              scheduler=args.scheduler, progress=bar.update)
            else:
                results = run_many(jobs, trials=args.trials, seed=args.seed, n_jobs=args.jobs,
                                   progress=bar.update)
        if not args.criteria:
            out = {"scenario": scenario["name"], "pendulum": scenario["pendulum"]["name"],
                   "winding": scenario["winding"], "seed": args.seed, "controllers": {}}
            for (name, _, _), (controller, _), res in zip(pairs, jobs, results):
                # Timed here, alone, whatever ran the trials (batches, workers, a cluster).
                timing = time_controller(controller, scenario, seed=args.seed,
                                         runs=min(TIMED_RUNS, args.trials))
                out["controllers"][name] = {
                    **summarise(res), **summarise_timing(timing, scenario["control_period"])}
        else:
            out = {"pendulum": base["pendulum"]["name"], "winding": base["winding"],
                   "seed": args.seed,
                   "trials": args.trials,
                   "criteria": {crit: {"levels": [lvl for lvl, _ in levels],
                                       "controllers": {name: [] for name in names}}
                                for crit, levels in plan.items()}}
            for (name, (crit, _), _), res in zip(pairs, results):
                out["criteria"][crit]["controllers"][name].append(summarise(res))
        if earlier is not None:
            try:
                out = merge_results(earlier, out)
            except (ValueError, KeyError, TypeError) as exc:
                raise ValueError(f"cannot merge {args.merge}: {exc}") from exc
    except (SolverDidNotConverge, ValueError, ImportError, ConnectionError) as exc:
        return _fail("robustness", exc)

    if "controllers" in out:
        for name, st in out["controllers"].items():
            residual = st["residual_rms_median"]
            background = (f", background {st['background_ms_max']:.0f} ms of "
                          f"{st['background_lead_ms']:.0f} ms lead"
                          if st["background_ms_max"] is not None else "")
            print(f"{name:>16}: {st['successes']}/{st['trials']} = {st['success_rate']:.3f} "
                  f"[{st['ci_low']:.3f}, {st['ci_high']:.3f}], residual "
                  + (f"{residual:.4f} rad" if residual is not None else "-")
                  + f", act() p50 {st['act_ms_p50']:.3f} ms, p99 {st['act_ms_p99']:.3f} ms"
                  + background)
    else:
        for crit, entry in out["criteria"].items():
            print(crit)
            for name, stats in entry["controllers"].items():
                rates = " ".join(f"{s['success_rate']:.2f}" for s in stats)
                print(f"  {name:>16}: levels {entry['levels']} -> {rates}")
        if args.plots:
            from dip_env.plots import plot_robustness

            path = Path(args.plots) / "robustness.png"
            plot_robustness(out, path)
            print(f"plot: {path}")
    if args.json:
        _write_json(args.json, out)
    return 0


# --- train-rl / eval-rl (Stable-Baselines3 baseline; needs the "rl" extra) --------------
def _add_train_rl_parser(sub):
    p = sub.add_parser("train-rl", help="train a Stable-Baselines3 policy (SAC, TQC or PPO)")
    p.add_argument("--algo", choices=("sac", "tqc", "ppo"), default="sac",
                   help="algorithm (default sac)")
    p.add_argument("--steps", type=int, help="environment steps (default: the YAML's n_timesteps)")
    p.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    p.add_argument("--out", default=None, help="output directory (default runs/<algo>_seed<S>)")
    p.add_argument("--hyperparams", metavar="YAML",
                   help="hyperparameter file, or the name of a shipped one such as sac_lab "
                   "(default: controllers/rl/hyperparams/<algo>.yml)")
    p.add_argument("--scenario", metavar="NAME|FILE",
                   help="train with domain randomisation over this robustness scenario (a "
                   "family such as lab): every episode a rig drawn as the benchmark draws a "
                   "trial (default: the hyperparameters' env.scenario; none in sac.yml, lab "
                   "in sac_lab.yml)")
    p.add_argument("--pendulum", metavar="NAME|FILE",
                   help="the pendulum to train on: a shipped name (dip, tip) or a YAML/JSON "
                   "parameter file (default: the hyperparameters' env.pendulum, dip in the "
                   "shipped files)")
    p.add_argument("--max-minutes", type=float,
                   help="wall-clock budget: stop after this many minutes, keeping the best models")
    p.add_argument("--tensorboard", action="store_true", help="also log to <out>/tensorboard")
    p.add_argument("--no-progress-bar", action="store_true", help="hide SB3's progress bar")
    return p


def _run_train_rl(args) -> int:
    try:
        from controllers.rl import train

        if args.steps is not None and args.steps < 1:
            raise ValueError(f"--steps must be a positive integer, got {args.steps}")
        if args.max_minutes is not None and not args.max_minutes > 0:
            raise ValueError(f"--max-minutes must be positive, got {args.max_minutes}")
        out = args.out or f"runs/{args.algo}_seed{args.seed}"
        config = train(args.algo, steps=args.steps, seed=args.seed, out=out,
                       tensorboard=args.tensorboard, hyperparams=args.hyperparams,
                       pendulum=args.pendulum, scenario=args.scenario,
                       max_seconds=None if args.max_minutes is None else 60 * args.max_minutes,
                       progress_bar=not args.no_progress_bar)
    except (ImportError, ValueError) as exc:
        return _fail("train-rl", exc)
    family = config["env"].get("scenario")
    print(f"{args.algo} on pendulum '{config['env']['pendulum']['name']}'"
          + (f", rigs of '{family['name']}'" if family else "") + ": "
          f"{config['timesteps']} steps in {config['wall_seconds']:.0f} s "
          f"({config['steps_per_second']:.0f} steps/s); policy in {out}")
    return 0


def _add_eval_rl_parser(sub):
    p = sub.add_parser("eval-rl", help="success rate of an RL policy on the benchmark swing-up")
    p.add_argument("--model", help="policy directory or its model.zip (default: the committed policy)")
    p.add_argument("--episodes", type=int, default=100, help="seeded episodes (default 100)")
    p.add_argument("--seed", type=int, default=0, help="run seed (default 0)")
    p.add_argument("--scenario", default="nominal",
                   help="scenario name or file (default nominal)")
    p.add_argument("--pendulum", metavar="NAME|FILE",
                   help="the pendulum, replacing the scenario's: a shipped name (dip, tip) or a "
                   "YAML/JSON parameter file (default: the policy's own; a policy runs only on "
                   "the pendulum it was trained on)")
    p.add_argument("--jobs", type=int, default=1, help="parallel workers (default 1)")
    p.add_argument("--json", metavar="FILE", help="write the summary as JSON")
    return p


def _run_eval_rl(args) -> int:
    try:
        from controllers.rl import evaluate, load_policy_controller
        from dip_env.robustness import load_scenario, with_pendulum

        if args.episodes < 1:
            raise ValueError(f"--episodes must be a positive integer, got {args.episodes}")
        controller = load_policy_controller(args.model)
        # The policy's own pendulum by default, so that a policy trained on another
        # pendulum runs on the shipped scenarios without naming it again.
        pendulum = args.pendulum or {"name": controller.pendulum_name,
                                     **controller.pendulum.to_dict()}
        scenario = with_pendulum(load_scenario(args.scenario), pendulum)
        summary = evaluate(controller, episodes=args.episodes, seed=args.seed,
                           scenario=scenario, n_jobs=args.jobs)
    except (ImportError, ValueError) as exc:
        return _fail("eval-rl", exc)
    summary["model"] = str(args.model) if args.model else "committed (controllers/rl/policies/sac_dip)"
    swing_up = summary["swing_up_time_mean"]
    print(f"RL policy on '{summary['scenario']}' with pendulum '{summary['pendulum']}': "
          f"{summary['successes']}/{summary['trials']} = "
          f"{summary['success_rate']:.3f} [{summary['ci_low']:.3f}, {summary['ci_high']:.3f}], "
          f"J_mean {summary['J_mean']:.2f} N^2 s, max force {summary['max_force_mean']:.1f} N, "
          + (f"swing-up time {swing_up:.2f} s" if swing_up is not None else "never balanced"))
    if args.json:
        _write_json(args.json, summary)
    return 0


# --- solve / sweep (optimal swing-up: inversion guess, direct seeds, indirect solver) ---
def _add_solve_parser(sub):
    p = sub.add_parser("solve", help="minimum-effort swing-up for one time t_f (indirect method)")
    p.add_argument("--tf", type=float, default=2.2, help="swing-up time in s (default 2.2)")
    p.add_argument("--pendulum", metavar="NAME|FILE", help=_PENDULUM_HELP)
    p.add_argument("--out", metavar="NPZ", help="save the optimal trajectory (NPZ + JSON metadata)")
    p.add_argument("--json", metavar="FILE", help="write the summary as JSON")
    p.add_argument("--plots", metavar="DIR", help="write the paper's Figs. 3-9 as PNG files")
    p.add_argument("--winding", default="best",
                   help="end state th_i(t_f) = pi w_i: comma-separated odd integers, e.g. 1,1 "
                        "(the paper's) or 1,-1 (--winding=-1,1 when it starts with a minus); "
                        "default 'best', the cheapest of every |w_i| = 1")
    # Resolved to controllers.swingup.DEFAULT_STARTS when run (importing it here would
    # load CasADi for every subcommand).
    p.add_argument("--starts", default=None,
                   help="comma-separated starts (default: all of swingup.DEFAULT_STARTS: "
                        "library, inversion, monotone, preswing, counterswing, delayed)")
    return p


def _run_solve(args) -> int:
    from controllers._bvp import SolverDidNotConverge
    from controllers.swingup import DEFAULT_STARTS, report
    from dip_env.model import resolve_pendulum

    try:
        params = resolve_pendulum(args.pendulum)
        text = ",".join(DEFAULT_STARTS) if args.starts is None else args.starts
        starts = [s.strip() for s in text.split(",") if s.strip()]
        summary, optimum, inversion, _ = report(args.tf, params, winding=args.winding,
                                                starts=starts)
    except (SolverDidNotConverge, ValueError, TypeError) as exc:
        return _fail("solve", exc)
    winding = ",".join(str(v) for v in summary["winding"])
    print(f"t_f = {summary['tf']:g} s, winding {winding}, optimal extremal from the "
          f"'{summary['start']}' start ({summary['solve_seconds']:.2f} s, "
          f"{summary['mesh_nodes']} nodes, residual {summary['max_residual']:.1e})")
    for key, result in summary["windings"].items():
        print(f"  winding {key}: " + (f"J = {result['J']:.4f} N^2 s ({result['start']} start)"
                                      if "J" in result else f"failed ({result['error']})"))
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
    if args.out:
        print(f"trajectory: {optimum.save(args.out)}")
    if args.plots:
        from controllers.plots import plot_swingup

        pair = [(inversion, "inversion-based"), (optimum, "optimal (indirect)")]
        pair = [(tr, label) for tr, label in pair if tr is not None]
        files = plot_swingup([tr for tr, _ in pair], args.plots,
                             labels=[label for _, label in pair])
        print(f"plots: {len(files)} files in {args.plots}")
    if args.json:
        _write_json(args.json, summary)
    return 0


def _add_sweep_parser(sub):
    p = sub.add_parser("sweep", help="effort-time curve J*(t_f) per winding and its envelope")
    p.add_argument("--tf-min", type=float, default=1.5, help="shortest t_f in s (default 1.5)")
    p.add_argument("--tf-max", type=float, default=6.0, help="longest t_f in s (default 6.0)")
    p.add_argument("--num", type=int, default=46, help="number of times (default 46)")
    p.add_argument("--pendulum", metavar="NAME|FILE", help=_PENDULUM_HELP)
    p.add_argument("--winding", default="best",
                   help="as for solve: 'best' (default: every |w_i| = 1, each drawn) or one")
    p.add_argument("--json", metavar="FILE", help="write the curve as JSON")
    p.add_argument("--plots", metavar="DIR", help="write effort_curve.png there")
    return p


def _run_sweep(args) -> int:
    import numpy as np

    from controllers._bvp import SolverDidNotConverge
    from controllers.swingup import sweep
    from dip_env.model import resolve_pendulum

    if args.num < 1:
        return _fail("sweep", f"--num must be positive, got {args.num}")
    if not 0 < args.tf_min <= args.tf_max:
        return _fail("sweep", f"need 0 < --tf-min <= --tf-max, got {args.tf_min}, {args.tf_max}")
    try:
        params = resolve_pendulum(args.pendulum)
    except ValueError as exc:
        return _fail("sweep", exc)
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
        return _fail("sweep", exc)
    failed = [r["tf"] for r in rows if r["J_optimal"] is None]
    if args.plots:
        from pathlib import Path

        from controllers.plots import plot_effort_curve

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
        _write_json(args.json, {"points": rows})
    if failed:
        print(f"dip-swingup sweep: no extremal found for t_f = {failed}", file=sys.stderr)
        return 2
    return 0


def _strict_json(value):
    """``value`` with every non-finite float replaced by None: "not reached" is null, and
    the output is strict JSON that any parser reads."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _strict_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_strict_json(v) for v in value]
    return value


def _write_json(path, data):
    from pathlib import Path

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(_strict_json(data), indent=2, allow_nan=False) + "\n")


def _fail(command: str, error) -> int:
    """Say what went wrong in one line on stderr, and return the usage-error exit code."""
    print(f"dip-swingup {command}: {error}", file=sys.stderr)
    return 2


_COMMANDS = {
    "info": (_add_info_parser, _run_info),
    "controllers": (_add_controllers_parser, _run_controllers),
    "track": (_add_track_parser, _run_track),
    "robustness": (_add_robustness_parser, _run_robustness),
    "solve": (_add_solve_parser, _run_solve),
    "sweep": (_add_sweep_parser, _run_sweep),
    "train-rl": (_add_train_rl_parser, _run_train_rl),
    "eval-rl": (_add_eval_rl_parser, _run_eval_rl),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dip-swingup",
        description="Optimal swing-up of a double inverted pendulum on a cart.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add_parser, _ in _COMMANDS.values():
        add_parser(sub)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    _, run = _COMMANDS[args.command]
    try:
        return run(args)
    except BrokenPipeError:
        # The reader (e.g. `| head`) left early: stop quietly, as Unix tools do.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


if __name__ == "__main__":
    sys.exit(main())
