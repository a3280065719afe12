"""Closed-loop rollouts per second: a plain single-env loop against joblib's loky workers.

The robustness benchmark runs thousands of seeded TVLQR episodes. This script
measures, in one run, the same trials of the ``realistic`` scenario

* in a plain loop in this process (the baseline), and
* through :func:`dip_env.robustness.run_trials` with joblib's loky backend
  (``n_jobs`` workers; the same call takes dask or ray backends on a cluster),

and prints rollouts per second and the speed-up. ``mujoco.rollout`` is not in
the comparison: it batches the physics of *open-loop* control sequences, while
a feedback controller must see each state before the next force is known.

Run: ``python benchmarks/bench_rollouts.py [--trials 40] [--jobs 2]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

import numpy as np

from dip_swingup.catalog import make_controller
from dip_env.robustness import load_scenario, run_trial, run_trials


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=40)
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args(argv)

    scenario = load_scenario("realistic")
    controller = make_controller("tvlqr", scenario)
    run_trial(controller, scenario, 99, 0)  # warm-up: imports, model compile

    start = time.perf_counter()
    plain = [run_trial(controller, scenario, 0, i) for i in range(args.trials)]
    plain_rate = args.trials / (time.perf_counter() - start)

    start = time.perf_counter()
    parallel = run_trials(controller, scenario, trials=args.trials, seed=0, n_jobs=args.jobs)
    parallel_rate = args.trials / (time.perf_counter() - start)

    as_array = lambda results: np.array([dataclasses.astuple(r) for r in results], float)  # noqa: E731
    if not np.array_equal(as_array(plain), as_array(parallel), equal_nan=True):
        raise SystemExit("parallel results differ from the plain loop: seeding is broken")
    steps = int(round((scenario["tf"] + scenario["hold_seconds"]) / scenario["control_period"]))
    print(f"{args.trials} closed-loop TVLQR rollouts of the 'realistic' scenario "
          f"({steps} control steps each), {os.cpu_count()} CPUs")
    print(f"  plain loop     : {plain_rate:7.2f} rollouts/s")
    print(f"  joblib loky x{args.jobs} : {parallel_rate:7.2f} rollouts/s "
          f"(includes starting the workers)")
    print(f"  speed-up       : {parallel_rate / plain_rate:.2f}x; identical results: yes")


if __name__ == "__main__":
    main()
