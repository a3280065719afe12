"""Several seeds of one RL configuration: each seed's snapshot chosen, every seed evaluated,
mean +- std over the seeds, the learning curves in one figure, the median seed named.

For each training run (one per seed, ``dip-swingup train-rl --seed S --out RUN``):

1. its snapshot is chosen on tuning trials (:func:`controllers.rl.evaluation.rank_snapshots`:
   ``--select-trials`` trials of ``--select-scenario``, run seed 1000);
2. the chosen policy runs the benchmark's evaluation trials (run seed 0) of every
   ``--evaluate`` scenario, the same trials for every seed.

Printed: one line per seed and scenario, then per scenario the success rate's mean +- std
over the seeds (sample std, ddof 1) with J and peak force, and the median seed (the seed
whose success on the first ``--evaluate`` scenario is the median; the lower middle for an
even count). ``--json`` writes all of it; ``--figure`` draws every seed's learning curve and
benchmark checks (:func:`controllers.rl.logs.plot_seed_curves`).

    .venv/bin/python benchmarks/rl_seeds.py runs/crossq_lab_seed0 runs/crossq_lab_seed1 \\
        runs/crossq_lab_seed2 --select-scenario lab --evaluate lab:500,harsh:200,realistic:200,nominal:100 \\
        --jobs 2 --json benchmarks/results/rl_lab_seeds.json --figure docs/_static/rl_lab_seeds.png
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

from controllers.rl import load_policy_controller
from controllers.rl.evaluation import TUNING_SEED, rank_snapshots, snapshot_timesteps
from controllers.rl.logs import plot_seed_curves
from dip_env.bench import load_scenario, run_trials, summarise


def parse_evaluate(text: str) -> list[tuple[str, int]]:
    """``"lab:500,harsh:200"`` -> [("lab", 500), ("harsh", 200)]."""
    out = []
    for item in text.split(","):
        name, _, trials = item.partition(":")
        if not name or not trials.isdigit() or int(trials) < 1:
            raise argparse.ArgumentTypeError(f"--evaluate items are NAME:TRIALS, got {item!r}")
        out.append((name, int(trials)))
    return out


def run_seed(run_dir: Path, args) -> dict:
    """One seed: its chosen snapshot and the evaluation of it."""
    start = time.perf_counter()
    config = json.loads((run_dir / "rl_config.json").read_text())
    ranked = rank_snapshots(run_dir, args.select_scenario, trials=args.select_trials,
                            top=args.top, n_jobs=args.jobs,
                            echo=lambda line: print(f"  {run_dir.name}: {line}", flush=True))
    chosen = ranked[0]
    policy_dir = Path(chosen["directory"])
    controller = load_policy_controller(policy_dir)
    evaluation = {}
    for name, trials in args.evaluate:
        scenario = load_scenario(name)
        controller.check_scenario(scenario)
        stats = summarise(run_trials(controller, scenario, trials=trials, seed=0,
                                     n_jobs=args.jobs))
        evaluation[name] = stats
        print(f"seed {config['seed']} ({chosen['policy']}): {name} {stats['successes']}/"
              f"{stats['trials']} = {100 * stats['success_rate']:.1f}%, J {stats['J_mean']:.0f}, "
              f"peak {stats['max_force_mean']:.1f} N", flush=True)
    return {"run": str(run_dir), "seed": int(config["seed"]), "algo": config["algo"],
            "timesteps_trained": int(config["timesteps"]),
            "wall_seconds_trained": float(config["wall_seconds"]),
            "steps_per_second": float(config["steps_per_second"]),
            "chosen": chosen["policy"], "chosen_directory": str(policy_dir),
            "chosen_timesteps": snapshot_timesteps(run_dir, chosen["policy"]),
            "selection": ranked, "evaluation": evaluation,
            "seconds": round(time.perf_counter() - start, 1)}


def aggregate(seeds: list[dict], scenarios: list[tuple[str, int]]) -> dict:
    """Per scenario: success rate, J and peak force, mean and std over the seeds."""
    out = {}
    for name, trials in scenarios:
        rates = [s["evaluation"][name]["success_rate"] for s in seeds]
        J = [s["evaluation"][name]["J_mean"] for s in seeds]
        peak = [s["evaluation"][name]["max_force_mean"] for s in seeds]
        spread = (lambda v: statistics.stdev(v) if len(v) > 1 else 0.0)
        out[name] = {"trials_per_seed": trials, "seeds": len(seeds),
                     "success_rate_mean": statistics.fmean(rates),
                     "success_rate_std": spread(rates),
                     "success_rates": rates,
                     "J_mean": statistics.fmean(J), "max_force_mean": statistics.fmean(peak)}
    return out


def median_seed(seeds: list[dict], scenario: str) -> dict:
    """The seed whose success on ``scenario`` is the median (the lower middle for an even
    count; ties by the seed number)."""
    ranked = sorted(seeds, key=lambda s: (s["evaluation"][scenario]["success_rate"], s["seed"]))
    return ranked[(len(ranked) - 1) // 2]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="train-rl output directories")
    parser.add_argument("--select-scenario", default="lab")
    parser.add_argument("--select-trials", type=int, default=100)
    parser.add_argument("--top", type=int, default=4)
    parser.add_argument("--evaluate", type=parse_evaluate,
                        default=parse_evaluate("lab:500,harsh:200,realistic:200,nominal:100"))
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--json", metavar="FILE")
    parser.add_argument("--figure", metavar="PNG")
    parser.add_argument("--title", default=None)
    args = parser.parse_args(argv)
    if args.select_trials < 1 or args.top < 1:
        parser.error("--select-trials and --top must be positive")
    for run in args.runs:
        if not (run / "rl_config.json").is_file():
            parser.error(f"{run} is not a finished train-rl run (no rl_config.json)")

    seeds = [run_seed(run, args) for run in args.runs]
    summary = aggregate(seeds, args.evaluate)
    first = args.evaluate[0][0]
    median = median_seed(seeds, first)
    print(f"\n{len(seeds)} seeds, chosen on {args.select_trials} tuning trials of "
          f"{args.select_scenario} (run seed {TUNING_SEED}); evaluation run seed 0:")
    for name, row in summary.items():
        per_seed = ", ".join(f"{100 * r:.1f}" for r in row["success_rates"])
        print(f"  {name:>10} ({row['trials_per_seed']} per seed): "
              f"{100 * row['success_rate_mean']:.1f} +- {100 * row['success_rate_std']:.1f}% "
              f"(seeds: {per_seed}), J {row['J_mean']:.0f} N^2 s, peak {row['max_force_mean']:.1f} N")
    print(f"median seed on {first}: seed {median['seed']} ({median['chosen_directory']})")
    if args.figure:
        plot_seed_curves({f"seed {s['seed']}": s["run"] for s in seeds}, args.figure,
                         title=args.title or f"{seeds[0]['algo']}, {len(seeds)} seeds",
                         selected={f"seed {s['seed']}": s["chosen_timesteps"] for s in seeds})
        print(f"figure: {args.figure}")
    if args.json:
        Path(args.json).write_text(json.dumps(
            {"select": {"scenario": args.select_scenario, "trials": args.select_trials,
                        "seed": TUNING_SEED, "top": args.top},
             "evaluation_seed": 0, "summary": summary, "median_seed": median["seed"],
             "seeds": seeds}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
