"""What limits an RL policy on a family: the family with one kind of imperfection taken out
at a time.

Each policy runs the same evaluation trials (run seed 0) of ``--scenario`` as it is, then of
the same family with one group of its imperfections switched off (set to zero), then with all
of them off. Where a group's removal raises the success rate most, that imperfection is what
the policy does not handle. Common random numbers: every variant draws the same trials, so a
change is the group's, not the draw's.

    .venv/bin/python benchmarks/rl_lab_ablation.py controllers/rl/policies/crossq_dip_lab \\
        RUN/benchmark_successes/00360000 --trials 200 --jobs 2 \\
        --json benchmarks/results/rl_lab_ablation.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from controllers.rl import load_policy_controller
from dip_env.bench import load_scenario, run_trials, summarise
from dip_env.bench.rollout import ANGLE_TOLERANCE

#: The imperfection groups, by the scenario keys set to zero to remove them.
GROUPS = {
    "parameter error": ("param_spread",),
    "friction": ("cart_friction", "joint_friction", "extra_cart_damping", "extra_joint_damping"),
    "encoder noise and resolution": ("position_noise", "quantization"),
    "force noise": ("action_noise",),
    "motor lag": ("force_lag",),
    "delay": ("delay",),
    "push": ("pulse_force",),
}


def without(scenario: dict, keys) -> dict:
    """The scenario with ``keys`` set to zero (pairs to a pair of zeros)."""
    out = dict(scenario)
    for key in keys:
        value = scenario[key]
        out[key] = [0.0, 0.0] if isinstance(value, list) and len(value) == 2 and all(
            isinstance(v, list) for v in value) else 0.0
    return out


def failure_modes(results) -> dict:
    """How the failed trials failed: the cart left the track; the links were not within
    ANGLE_TOLERANCE of upright at the end (no catch, or a fall); or they were upright at the
    end but not held over the whole success window (caught late, or a rate above
    RATE_TOLERANCE in it)."""
    modes = {"left the track": 0, "not upright at the end": 0, "upright, not held": 0}
    for r in results:
        if r.success:
            continue
        if r.terminated:
            modes["left the track"] += 1
        elif not r.final_angle_error < ANGLE_TOLERANCE:
            modes["not upright at the end"] += 1
        else:
            modes["upright, not held"] += 1
    return modes


def variants(scenario: dict) -> dict:
    """name -> scenario: the family itself, without each group, without all of them."""
    out = {"as it is": scenario}
    for name, keys in GROUPS.items():
        out[f"no {name}"] = without(scenario, keys)
    out["none of them"] = without(scenario, [k for keys in GROUPS.values() for k in keys])
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("policies", nargs="+", type=Path, help="policy directories")
    parser.add_argument("--scenario", default="lab")
    parser.add_argument("--trials", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--json", metavar="FILE")
    args = parser.parse_args(argv)
    if args.trials < 1:
        parser.error("--trials must be positive")
    base = load_scenario(args.scenario)
    table = {}
    for policy in args.policies:
        controller = load_policy_controller(policy)
        rows = {}
        for name, scenario in variants(base).items():
            start = time.perf_counter()
            controller.check_scenario(scenario)
            results = run_trials(controller, scenario, trials=args.trials, seed=args.seed,
                                 n_jobs=args.jobs)
            stats = summarise(results)
            rows[name] = {key: stats[key] for key in ("successes", "trials", "success_rate",
                                                      "ci_low", "ci_high", "J_mean",
                                                      "max_force_mean",
                                                      "swing_up_time_mean")}
            rows[name]["failures"] = failure_modes(results)
            print(f"{policy}: {name:>34}: {stats['successes']:>4}/{stats['trials']} = "
                  f"{100 * stats['success_rate']:5.1f}%  "
                  f"[{100 * stats['ci_low']:.1f}, {100 * stats['ci_high']:.1f}]  "
                  f"failures {rows[name]['failures']} ({time.perf_counter() - start:.0f} s)",
                  flush=True)
        table[str(policy)] = rows
    if args.json:
        Path(args.json).write_text(json.dumps(
            {"scenario": args.scenario, "seed": args.seed, "trials": args.trials,
             "groups": {k: list(v) for k, v in GROUPS.items()}, "policies": table},
            indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
