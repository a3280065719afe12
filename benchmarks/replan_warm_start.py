"""IPOPT iterations of the re-plans, started from zero multipliers and from the reference's.

Runs ``--trials`` seeded episodes of a re-planning controller on a scenario (carried to
``--pendulum`` when given, as ``bench_realtime.py`` does), records every re-plan the
controller makes (its start, model, guess, bounds and the multipliers it passes,
:func:`controllers.optimal.replan.reference_duals`), then solves each again twice in this
process: with zero multipliers and with the controller's. Prints the iterations of each
and the largest relative difference of the two optima's costs. The numbers of
``docs/design/realtime.md`` ("The reference's multipliers").

    .venv/bin/python benchmarks/replan_warm_start.py --scenario realistic --controller tvlqr-adaptive
    .venv/bin/python benchmarks/replan_warm_start.py --scenario realistic \\
        --pendulum benchmarks/pendulums/tiny_dip.yaml
    .venv/bin/python benchmarks/replan_warm_start.py --scenario tip-realistic --controller tvlqr-rig
"""

from __future__ import annotations

import argparse

import numpy as np

from controllers.errors import SolverDidNotConverge
from controllers.optimal import replan as replan_module
from dip_env.bench import load_scenario, run_trial
from dip_env.bench.scenario import scaled_scenario
from dip_swingup.catalog import make_controller


def recorded_replans(controller_name: str, scenario: dict, trials: int) -> list:
    """Every re-plan of ``trials`` episodes (seed 0): (problem, arguments, keywords)."""
    records = []
    solve = replan_module.ReplanProblem.solve_with_duals

    def recording(problem, *args, **kwargs):
        records.append((problem, args, kwargs))
        return solve(problem, *args, **kwargs)

    controller = make_controller(controller_name, scenario)
    replan_module.ReplanProblem.solve_with_duals = recording
    try:
        for trial in range(trials):
            run_trial(controller, scenario, 0, trial)
    finally:
        replan_module.ReplanProblem.solve_with_duals = solve
    return records


def iterations(problem, args, kwargs, duals):
    """(IPOPT iterations, cost) of one re-plan with ``duals``, or ("failed", nan)."""
    try:
        plan, _ = problem.solve_with_duals(*args, **{**kwargs, "duals": duals})
    except SolverDidNotConverge:
        return "failed", float("nan")
    return plan.settings["ipopt_iterations"], plan.cost


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenario", default="realistic")
    parser.add_argument("--controller", default="tvlqr-adaptive")
    parser.add_argument("--pendulum", metavar="FILE", help="carry the scenario to this pendulum")
    parser.add_argument("--trials", type=int, default=10)
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    if args.pendulum:
        scenario = scaled_scenario(scenario, args.pendulum)
    records = recorded_replans(args.controller, scenario, args.trials)
    # A re-plan made without multipliers (where the reference's own re-plan did not
    # converge) has nothing to compare; the count printed says how many are left.
    records = [r for r in records if r[2].get("duals") is not None]
    cold, warm, gaps = [], [], []
    for problem, a, kw in records:
        (n0, j0), (n1, j1) = (iterations(problem, a, kw, d) for d in (None, kw["duals"]))
        cold.append(n0)
        warm.append(n1)
        if np.isfinite(j0) and np.isfinite(j1):
            gaps.append(abs(j1 - j0) / abs(j0))
    where = args.scenario + (f" carried to {args.pendulum}" if args.pendulum else "")
    print(f"{args.controller} on {where}: {len(records)} re-plans of {args.trials} trials")
    print(f"  IPOPT iterations, zero multipliers:       {cold}")
    print(f"  IPOPT iterations, the reference's:        {warm}")
    if gaps:
        print(f"  largest relative difference of the costs: {max(gaps):.1e}")


if __name__ == "__main__":
    main()
