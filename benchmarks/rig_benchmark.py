"""``tvlqr-rig`` on a family: success, residual angle error and compute time, in one run.

The same seeded trials as ``dip-swingup robustness --scenario FAMILY --seed SEED``
(:func:`dip_env.robustness.run_trial`), with per trial the residual angle error (the
RMS over the success window of the largest link's distance from upright) and the
wall time of every ``act()`` call, without the background work the controller
declares (:class:`dip_env.protocols.DeclaresBackgroundWork`), which is timed
against its lead instead.

Run: ``python benchmarks/rig_benchmark.py --scenario lab --trials 500 --seed 0
[--jobs 2] [--json FILE]``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from dip_env.model import upright_error
from dip_env.robustness import load_scenario, run_trial, wilson_interval


class _Timed:
    """Wraps a controller and records the wall time of each act() without its background work."""

    def __init__(self, controller):
        self.controller = controller
        self.act_seconds, self.background = [], []

    def reset(self):
        self.controller.reset()

    def act(self, t, observation):
        start = time.perf_counter()
        u = self.controller.act(t, observation)
        total = time.perf_counter() - start
        background = self.controller.background_seconds()
        self.act_seconds.append(total - background)
        if background > 0:
            self.background.append(background)
        return u


def _chunk(name, scenario, seed, trials):
    from dip_swingup.catalog import make_controller

    timed = _Timed(make_controller(name, scenario))
    window = int(round(scenario["success_window"] / scenario["control_period"]))
    out = []
    for i in trials:
        record = []
        result = run_trial(timed, scenario, seed, i, record=record)
        states = np.array([x for _, x, _ in record])
        links = (states.shape[1] - 2) // 2
        err = upright_error(states[:, 1:1 + links]).max(axis=1)
        residual = float(np.sqrt(np.mean(err[-window:] ** 2))) if len(err) >= window else None
        out.append({"success": bool(result.success), "residual": residual})
    return out, timed.act_seconds, timed.background, timed.controller.background_lead


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", required=True)
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--controller", default="tvlqr-rig")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    from joblib import Parallel, delayed

    scenario = load_scenario(args.scenario)
    period = scenario["control_period"]
    chunks = [c.tolist() for c in np.array_split(np.arange(args.trials), 4 * args.jobs) if c.size]
    parts = Parallel(n_jobs=args.jobs, backend="loky")(
        delayed(_chunk)(args.controller, scenario, args.seed, c) for c in chunks)
    trials = [t for p in parts for t in p[0]]
    acts = np.concatenate([p[1] for p in parts])
    background = np.concatenate([p[2] for p in parts]) if any(p[2] for p in parts) else np.array([])
    lead = parts[0][3]
    k = sum(t["success"] for t in trials)
    low, high = wilson_interval(k, len(trials))
    residuals = [t["residual"] for t in trials if t["residual"] is not None]
    summary = {
        "controller": args.controller, "scenario": scenario["name"], "seed": args.seed,
        "trials": len(trials), "successes": k, "ci_low": low, "ci_high": high,
        "residual_median": float(np.median(residuals)) if residuals else None,
        "residual_median_successful": float(np.median(
            [t["residual"] for t in trials if t["success"]])) if k else None,
        "act_ms_p50": float(np.percentile(acts, 50) * 1e3),
        "act_ms_p99": float(np.percentile(acts, 99) * 1e3),
        "act_ms_max": float(acts.max() * 1e3),
        "deadline_misses": int(np.sum(acts > period)), "act_calls": int(acts.size),
        "background_lead_s": lead,
        "background_s_p50": float(np.median(background)) if background.size else None,
        "background_s_max": float(background.max()) if background.size else None,
        "background_over_lead": int(np.sum(background > lead)) if background.size else 0,
    }
    print(f"{args.controller} on {scenario['name']} (seed {args.seed}): {k}/{len(trials)} = "
          f"{100 * k / len(trials):.1f}% [{100 * low:.1f}, {100 * high:.1f}]")
    print(f"  residual angle error, median over trials: {summary['residual_median']:.4f} rad")
    print(f"  act(): p50 {summary['act_ms_p50']:.3f} ms, p99 {summary['act_ms_p99']:.3f} ms, "
          f"max {summary['act_ms_max']:.1f} ms; {summary['deadline_misses']} of "
          f"{summary['act_calls']} over the {1e3 * period:.0f} ms period")
    if background.size:
        print(f"  background work: median {summary['background_s_p50']:.3f} s, max "
              f"{summary['background_s_max']:.3f} s against a lead of {lead:.3f} s "
              f"({summary['background_over_lead']} over)")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(summary, indent=2) + "\n")


if __name__ == "__main__":
    main()
