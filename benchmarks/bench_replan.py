"""Does ``tvlqr-adaptive``'s mid-swing computation fit in the time it allows itself?

The controller identifies the model at ``identify_at``, predicts the state at
``identify_at + lead`` and switches to the re-planned TVLQR there. On a rig the
identification, prediction, re-plan (IPOPT) and TVLQR design must finish within
``lead``. This script runs seeded ``hard`` trials, collects that wall time per
episode and prints its median, 90th percentile and maximum as fractions of the
lead, beside the fast path of the nominal solver pipeline (inversion guess +
indirect solve of the full swing-up; median of 3) timed in the same run.

Run: ``python benchmarks/bench_replan.py [--trials 30]`` (one process, nothing else running).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from dip_swingup.catalog import make_controller
from controllers.optimal.swingup import solve
from dip_env.bench import load_scenario, run_trial, validate_scenario


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=30)
    parser.add_argument("--winding", default="paper",
                        help="the reference (default paper: the one the committed results were "
                             "measured on; 'best' for today's default)")
    args = parser.parse_args(argv)

    scenario = validate_scenario({**load_scenario("hard"), "winding": args.winding})
    controller = make_controller("tvlqr-adaptive", scenario)
    run_trial(controller, scenario, 99, 0)  # warm-up: NLP build, imports
    lead = controller.settings.replan_lead

    seconds, events = [], []
    for i in range(args.trials):
        run_trial(controller, scenario, 0, i)
        seconds.append(controller.replan_seconds)
        events.append(controller.last_event)
    seconds = np.array(seconds)

    pipeline_runs = []
    for _ in range(3):
        start = time.perf_counter()
        solve(scenario["tf"], starts=("inversion",), direct_seed=False)
        pipeline_runs.append(time.perf_counter() - start)
    pipeline = float(np.median(pipeline_runs))

    replanned = sum(e == "replanned" for e in events)
    print(f"hard, {args.trials} trials: {replanned} re-planned; lead allowed {lead:.3f} s")
    for name, value in (("median", np.median(seconds)), ("90th percentile", np.percentile(seconds, 90)),
                        ("max", seconds.max())):
        print(f"  {name:16s} {value:.3f} s = {value / lead:.2f} x lead")
    print(f"  solver fast path (full swing-up, inversion start) in the same run: {pipeline:.3f} s; "
          f"median re-plan = {np.median(seconds) / pipeline:.2f} x that")


if __name__ == "__main__":
    main()
