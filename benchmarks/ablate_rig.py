"""What each lever of ``tvlqr-rig`` is worth: the ablation table.

On tuning trials (run seeds 1000 and 2000, disjoint from the benchmark's seed 0) of
the ``lab`` and ``harsh`` families, it counts the successes of ``tvlqr-rig`` as
shipped, of the same controller with one lever taken away at a time, and of the
encoder-only and adaptive baselines, and reports the median residual angle error
(the RMS over the success window of the largest link's distance from upright,
median over trials).

Run: ``python benchmarks/ablate_rig.py [--trials 100] [--jobs 2] [--json FILE]``
(about 0.3 s per trial and core). ``--variant 'name:{"dither": {"amplitude": 8.0}}'`` adds
a variant with other :class:`controllers.tracking.rig.RigSettings` (a Python literal: for each
group the fields to change), for tuning; ``--only`` runs just the named variants. What the
levers were worth when tuned: ``docs/design/rig_tuning.md``.
"""

from __future__ import annotations

import argparse
import ast
import json
import time
from pathlib import Path

import numpy as np

from controllers.tracking.rig import RigSettings
from controllers.tuning import load_settings
from dip_env.model import resolve_pendulum, upright_error
from dip_env.bench import load_scenario, run_trial, validate_scenario, wilson_interval

SEEDS = (1000, 2000)
SCENARIOS = ("lab", "harsh")

#: The DIP's tuned settings (controllers/tuned/dip/rig.yaml), which the variants change.
SHIPPED = load_settings(RigSettings, resolve_pendulum("dip"), "rig")

#: Variants: name -> (catalog controller, changes to its RigSettings: for each group the
#: fields to change, applied by :meth:`RigSettings.replaced`, i.e. dataclasses.replace).
VARIANTS = {
    "tvlqr-rig": ("tvlqr-rig", {}),
    # The balance after t_f (RigSettings.balance and dither), one part at a time, then all.
    "plain balance (the tvlqr-rig before the tuned balance)": (
        "tvlqr-rig", {"balance": {"actuator": False, "filter_lag": False, "excursions": None,
                                  "accel_std": None, "delay": None},
                      "dither": {"amplitude": 0.0}}),
    "no dither after t_f": ("tvlqr-rig", {"dither": {"amplitude": 0.0}}),
    "no push fitted in the identification": ("tvlqr-rig", {"replan": {"push_duration": None}}),
    "balance delay not identified (change 10)": ("tvlqr-rig", {"balance": {"delay": None}}),
    "dither 8 N (change 10)": ("tvlqr-rig", {"dither": {"amplitude": 8.0}}),
    "8 N dither, delay not identified (the tvlqr-rig before change 10)": (
        "tvlqr-rig", {"dither": {"amplitude": 8.0}, "balance": {"delay": None}}),
    "both link rates weighted 0.4 rad/s (change 5)": (
        "tvlqr-rig", {"balance": {"excursions": {**SHIPPED.balance.excursions, "e_thd": 0.4}}}),
    "a stronger dither (16 N)": ("tvlqr-rig", {"dither": {"amplitude": 16.0}}),
    "balance not designed with the delay and lag": (
        "tvlqr-rig", {"balance": {"actuator": False, "delay": None}}),
    "filter not told of the lag after t_f": ("tvlqr-rig", {"balance": {"filter_lag": False}}),
    "the design's balance weights": ("tvlqr-rig", {"balance": {"excursions": None}}),
    "the swing's filter noise after t_f (30 m/s^2)": (
        "tvlqr-rig", {"balance": {"accel_std": None}}),
    "quieter filter after t_f (3 m/s^2)": ("tvlqr-rig", {"balance": {"accel_std": 3.0}}),
    "a cost on the command's rate (1000 N/s)": ("tvlqr-rig", {"balance": {"command_rate": 1000.0}}),
    "friction feedforward at arrival (1.5 N)": ("tvlqr-rig", {"balance": {"friction": 1.5}}),
    "faster observer after t_f (200 N/sqrt(s))": (
        "tvlqr-rig", {"balance": {"disturbance_std": 200.0}}),
    "low-passed compensation after t_f (20 ms)": (
        "tvlqr-rig", {"balance": {"compensation_lag": 0.02}}),
    "half the identified Coulomb friction compensated": (
        "tvlqr-rig", {"friction": {"compensation": True, "scale": 0.5}}),
    "rates from differences (no filter)": (
        "tvlqr-rig", {"estimation": {"filter": False, "disturbance_compensation": False}}),
    "no disturbance observer": ("tvlqr-rig", {"estimation": {"disturbance_compensation": False}}),
    "slower observer (30 N/sqrt(s))": ("tvlqr-rig", {"estimation": {"disturbance_std": 30.0}}),
    "faster observer (300 N/sqrt(s))": ("tvlqr-rig", {"estimation": {"disturbance_std": 300.0}}),
    "identification on differenced rates": ("tvlqr-rig", {"replan": {"smoother": "difference"}}),
    "no lag in the model": ("tvlqr-rig", {"lag_model": False}),
    "one re-plan, at 0.5 s": ("tvlqr-rig", {"replan": {"identify_at": (0.5,)}}),
    "the second re-plan at 1.0 s": ("tvlqr-rig", {"replan": {"identify_at": (0.5, 1.0)}}),
    "one re-plan and no push fitted (the tvlqr-rig before changes 8-9)": (
        "tvlqr-rig", {"replan": {"identify_at": (0.5,), "push_duration": None}}),
    "lead 0.15 s (too short for this machine)": ("tvlqr-rig", {"replan": {"lead": 0.15}}),
    "with identified Coulomb compensation": ("tvlqr-rig", {"friction": {"compensation": True}}),
    "re-planned cart within 0.9 m": ("tvlqr-rig", {"replan": {"cart_limit": 0.9}}),
    "tvlqr-adaptive": ("tvlqr-adaptive", None),
    "tvlqr-kf": ("tvlqr-kf", None),
}


def _controller(name, changes, scenario):
    from dip_swingup.catalog import make_controller

    controller = make_controller(name, scenario)
    if changes:
        controller = controller.with_settings(controller.settings.replaced(changes))
    return controller


def _chunk(name, changes, scenario, seed, trials):
    controller = _controller(name, changes, scenario)
    window = int(round(scenario["success_window"] / scenario["control_period"]))
    out = []
    for i in trials:
        record = []
        result = run_trial(controller, scenario, seed, i, record=record)
        states = np.array([x for _, x, _ in record])
        links = (states.shape[1] - 2) // 2
        err = upright_error(states[:, 1:1 + links]).max(axis=1)
        residual = float(np.sqrt(np.mean(err[-window:] ** 2))) if len(err) >= window else float("inf")
        out.append((bool(result.success), residual))
    return out


def evaluate(name, changes, scenario, seed, trials, jobs):
    """Successes and residuals (rad) of one variant on ``trials`` trials of one run seed."""
    from joblib import Parallel, delayed

    chunks = [c.tolist() for c in np.array_split(np.arange(trials), max(1, 2 * jobs)) if c.size]
    parts = Parallel(n_jobs=jobs, backend="loky")(
        delayed(_chunk)(name, changes, scenario, seed, c) for c in chunks)
    results = [r for part in parts for r in part]
    return [s for s, _ in results], [r for _, r in results]


def _parse_variant(text):
    label, _, body = text.partition(":")
    changes = ast.literal_eval(body.strip())
    if not isinstance(changes, dict):
        raise ValueError(f"variant {text!r}: give a mapping of RigSettings changes")
    SHIPPED.replaced(changes)  # refuse an unknown or bad setting before any trial
    return label.strip(), ("tvlqr-rig", changes)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=100, help="trials per seed and family")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--seeds", type=int, nargs="+", default=list(SEEDS))
    parser.add_argument("--scenarios", nargs="+", default=list(SCENARIOS))
    parser.add_argument("--variant", action="append", default=[],
                        help="extra variant 'name:{group: {field: value}}' of RigSettings changes")
    parser.add_argument("--only", nargs="+", help="run only these variants")
    parser.add_argument("--json", type=Path, help="write the table here")
    parser.add_argument("--winding", default="paper",
                        help="the reference (default paper: the one the tuning was done on; 'best' for today's default)")
    args = parser.parse_args(argv)
    if 0 in args.seeds:
        parser.error("seed 0 is the benchmark's: tune on other seeds")
    variants = dict(VARIANTS)
    variants.update(_parse_variant(v) for v in args.variant)
    names = args.only or list(variants)
    unknown = [n for n in names if n not in variants]
    if unknown:
        parser.error(f"unknown variants {unknown}; known: {list(variants)}")
    scenarios = {s: validate_scenario({**load_scenario(s), "winding": args.winding})
                 for s in args.scenarios}
    table = {}
    for name in names:
        controller, changes = variants[name]
        row = {}
        for sname, scenario in scenarios.items():
            successes, residuals = [], []
            start = time.perf_counter()
            for seed in args.seeds:
                s, r = evaluate(controller, changes, scenario, seed, args.trials, args.jobs)
                successes += s
                residuals += r
            k, n = sum(successes), len(successes)
            low, high = wilson_interval(k, n)
            median = float(np.median(residuals))
            # A trial that leaves the track has no success window: its residual counts as
            # infinite in the median, and a median that is infinite is written as null.
            row[sname] = {"successes": k, "trials": n, "ci_low": low, "ci_high": high,
                          "residual_median": median if np.isfinite(median) else None,
                          "residual_median_successful": (
                              float(np.median([r for r, s in zip(residuals, successes) if s]))
                              if k else None)}
            print(f"{name:40s} {sname:6s} {k:4d}/{n} = {100 * k / n:5.1f}% "
                  f"[{100 * low:.1f}, {100 * high:.1f}]  residual median "
                  f"{median:.4f} rad  ({time.perf_counter() - start:.0f} s)",
                  flush=True)
        table[name] = {"controller": controller, "changes": changes, "scenarios": row}
    if args.json:
        out = {"seeds": args.seeds, "trials_per_seed": args.trials, "variants": table}
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2, allow_nan=False, default=list) + "\n")


if __name__ == "__main__":
    main()
