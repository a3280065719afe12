"""Choose the snapshot of a training run to keep, on tuning trials only.

A run of ``dip-swingup train-rl`` checks its policy every ``eval.eval_freq`` steps
(``benchmark_evals.csv``) and saves each snapshot with a success to
``benchmark_successes/<timesteps>/``, the best check so far to ``best_benchmark/``,
EvalCallback's best to ``eval/`` and the last policy to the run directory itself.
This script takes the ``--top`` saved snapshots with the most successes in those
checks (ties: the later snapshot) and the other three, runs each on ``--trials``
trials of ``--scenario`` with run seed 1000 (tuning seeds, disjoint from the
benchmark's evaluation seed 0), and ranks them by successes, then by the median
final angle error over all trials. It prints one line per policy and, with
``--json``, writes the table; the benchmark's evaluation seeds are never run.

Run: ``python benchmarks/select_rl_snapshot.py RUN_DIR [--scenario lab] [--trials 100]
[--top 6] [--jobs 2] [--json FILE]`` (about 0.1-0.3 s per trial and core).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path

import numpy as np

from controllers.rl import load_policy_controller
from dip_env.bench import load_scenario, run_trials, summarise

#: Tuning run seed: the benchmark evaluates with run seed 0.
SEED = 1000


def candidates(run_dir: Path, top: int) -> list[tuple[str, Path, int | None]]:
    """(label, directory, check successes) of the policies to compare.

    The ``top`` saved snapshots with the most check successes (label: their
    timesteps), then ``best_benchmark``, ``eval`` and ``last`` where the run wrote
    them (check successes None: not recorded per directory).

    Parameters
    ----------
    run_dir : Path
        A training run's output directory.
    top : int
        How many to return.

    Raises
    ------
    ValueError
        When the run has no ``benchmark_evals.csv``, or no policy at all.
    """
    evals = run_dir / "benchmark_evals.csv"
    if not evals.is_file():
        raise ValueError(f"{run_dir} has no benchmark_evals.csv: not a train-rl run directory")
    with evals.open() as fh:
        rows = [(int(r["timesteps"]), int(r["success"])) for r in csv.DictReader(fh)]
    saved = [(t, k) for t, k in rows
             if (run_dir / "benchmark_successes" / f"{t:08d}" / "model.zip").is_file()]
    out = [(str(t), run_dir / "benchmark_successes" / f"{t:08d}", k)
           for t, k in sorted(saved, key=lambda r: (r[1], r[0]), reverse=True)[:top]]
    for label, directory in (("best_benchmark", run_dir / "best_benchmark"),
                             ("eval", run_dir / "eval"), ("last", run_dir)):
        if (directory / "model.zip").is_file() and (directory / "rl_config.json").is_file():
            out.append((label, directory, None))
    if not out:
        raise ValueError(f"{run_dir} has no policy")
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--scenario", default="lab")
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--top", type=int, default=6)
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--json", metavar="FILE")
    args = parser.parse_args(argv)
    if args.trials < 1 or args.top < 1:
        parser.error("--trials and --top must be positive")
    scenario = load_scenario(args.scenario)
    table = []
    for label, directory, check in candidates(args.run_dir, args.top):
        controller = load_policy_controller(directory)
        controller.check_scenario(scenario)
        results = run_trials(controller, scenario, trials=args.trials, seed=SEED,
                             n_jobs=args.jobs)
        errors = [r.final_angle_error if math.isfinite(r.final_angle_error) else math.inf
                  for r in results]
        stats = summarise(results)
        table.append({"policy": label, "check_successes": check, "directory": str(directory),
                      "final_angle_error_median": float(np.median(errors)), **stats})
        residual = stats["residual_rms_median"]
        print(f"{label:>14} (check {check}): {stats['successes']}/{stats['trials']} "
              f"[{stats['ci_low']:.3f}, {stats['ci_high']:.3f}], median final angle error "
              f"{table[-1]['final_angle_error_median']:.3f} rad, residual "
              + (f"{residual:.4f} rad" if residual is not None else "-"), flush=True)
    table.sort(key=lambda r: (-r["successes"], r["final_angle_error_median"]))
    print(f"chosen: {table[0]['policy']} ({table[0]['directory']})")
    if args.json:
        Path(args.json).write_text(json.dumps({"scenario": scenario["name"], "seed": SEED,
                                               "trials": args.trials, "ranked": table},
                                              indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
