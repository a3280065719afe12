"""Choose the snapshot of a training run to keep, on tuning trials only.

A thin command over :func:`controllers.rl.evaluation.rank_snapshots`: the ``--top`` saved
snapshots of a ``dip-swingup train-rl`` run with the most successes in its benchmark
checks (ties: the later snapshot), its ``best_benchmark``, ``eval`` and last policies, each
on ``--trials`` trials of ``--scenario`` with run seed 1000 (tuning seeds, disjoint from the
benchmark's evaluation seed 0), ranked by successes, then by the median final angle error
over all trials. It prints one line per policy and, with ``--json``, writes the table; the
benchmark's evaluation seeds are never run.

Run: ``python benchmarks/select_rl_snapshot.py RUN_DIR [--scenario lab] [--trials 100]
[--top 6] [--jobs 2] [--json FILE]`` (about 0.1-0.3 s per trial and core).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from controllers.rl.evaluation import TUNING_SEED, rank_snapshots
from dip_env.bench import load_scenario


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
    table = rank_snapshots(args.run_dir, scenario, trials=args.trials, top=args.top,
                           n_jobs=args.jobs, echo=lambda line: print(line, flush=True))
    print(f"chosen: {table[0]['policy']} ({table[0]['directory']})")
    if args.json:
        Path(args.json).write_text(json.dumps({"scenario": scenario["name"], "seed": TUNING_SEED,
                                               "trials": args.trials, "ranked": table},
                                              indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
