"""Settings derived by rule for pendulums nobody tuned: how often they swing up and balance.

Three experiment pendulums (``benchmarks/pendulums/``: a light bench-top DIP, a heavy long
DIP and a mid-sized DIP on a shorter track; and the heavy one with a 100 N force limit) get
their settings derived from the DIP's tuned ones by the rules of :mod:`controllers.derived` (``docs/design/derived_settings.md``). Each
meets the ``realistic`` scenario and the ``lab`` family scaled to it
(:func:`dip_env.bench.scenario.scaled_scenario`, written to ``benchmarks/scenarios/``),
through ``dip-swingup robustness`` with tvlqr, tvlqr-kf, tvlqr-adaptive and tvlqr-rig, on
tuning seeds and on the held-out seed 0.

The check on the DIP itself: its tuned settings against those the rules derive for it from
the triple's (as if the DIP were not shipped and the triple were its reference), for
``tvlqr-rig`` on ``lab`` and ``harsh`` (tuning seeds), and the TVLQR excursions alone
derived from the triple's with the DIP's tuned rig settings.

Run: ``python benchmarks/derived_settings.py [--trials 100] [--jobs 2] [--seeds 1000 0]
[--only light_dip,heavy_dip,mid_dip] [--no-dip-check] [--borrowed]``; the results (each run's
``dip-swingup`` command, and each invocation of this script) are merged into
``benchmarks/results/derived_settings.json``. ``--borrowed`` adds the baseline: the same
scenarios with the DIP's tuned values unchanged (the fallback before the rules). About 2-3
minutes per pendulum and scenario for 100 trials of the four controllers on two cores.
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from controllers.tracking.adaptive import AdaptiveSettings
from controllers.tracking.rig import RigController, RigSettings
from controllers.tracking.tvlqr import (TVLQRSettings, design_tvlqr, friction_robust_balance_gain,
                                       with_balance_gain)
from controllers.tuning import settings_with_origin
from dip_env.bench import load_scenario, run_trial, wilson_interval
from dip_env.bench.scenario import nominal_scenario, scaled_scenario, scenario_params
from dip_env.model import load_pendulum

ROOT = Path(__file__).resolve().parent
PENDULUMS = ("light_dip", "heavy_dip", "mid_dip", "heavy_dip_100n")
SCENARIOS = {"realistic-like": "realistic", "lab-like": "lab"}
CONTROLLERS = ("tvlqr", "tvlqr-kf", "tvlqr-adaptive", "tvlqr-rig")
RESULTS = ROOT / "results" / "derived_settings.json"
TOPICS = ((TVLQRSettings, "tvlqr"), (RigSettings, "rig"))


def pendulum_file(name: str) -> Path:
    """The experiment pendulum's YAML file."""
    return ROOT / "pendulums" / f"{name}.yaml"


def write_scenarios(pendulums) -> dict:
    """Write the scaled scenarios of each pendulum; {(pendulum, label): path}."""
    out = {}
    for pendulum in pendulums:
        for label, base in SCENARIOS.items():
            path = ROOT / "scenarios" / f"{label}-{pendulum}.json"
            scenario = scaled_scenario(load_scenario(base), pendulum_file(pendulum),
                                       f"{label}-{pendulum}")
            path.write_text(json.dumps(scenario, indent=2) + "\n")
            out[pendulum, label] = path
    return out


def robustness(scenario: Path, pendulum: Path, seed: int, trials: int, jobs: int) -> dict:
    """Run ``dip-swingup robustness`` and return {controller: successes} and the command."""
    rel = [str(p.relative_to(ROOT.parent)) for p in (scenario, pendulum)]
    args = ["dip-swingup", "robustness", "--scenario", rel[0], "--pendulum", rel[1],
            "--controllers", ",".join(CONTROLLERS), "--trials", str(trials), "--jobs", str(jobs),
            "--seed", str(seed)]
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out.json"
        exe = Path(sys.executable).with_name("dip-swingup")
        subprocess.run([str(exe), *args[1:], "--json", str(out)], check=True, cwd=ROOT.parent,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        data = json.loads(out.read_text())
    keep = ("successes", "trials", "J_mean", "max_force_mean", "residual_rms_median")
    counts = {name: {k: _plain(data["controllers"][name][k]) for k in keep}
              for name in CONTROLLERS}
    return {"command": shlex.join(args), "controllers": counts}


# --- the DIP check ---------------------------------------------------------------------------
def _dip_variants():
    """{variant: (TVLQRSettings, RigSettings)} of the DIP check."""
    dip, tip = load_pendulum("dip"), load_pendulum("tip")
    tuned = {topic: settings_with_origin(cls, dip, topic)[0] for cls, topic in TOPICS}
    from_tip = {topic: cls.derived(dip, tip, settings_with_origin(cls, tip, topic)[0])
                for cls, topic in TOPICS}
    return {"tuned": (tuned["tvlqr"], tuned["rig"]),
            "excursions derived from the triple's, rig tuned": (from_tip["tvlqr"], tuned["rig"]),
            "all derived from the triple's": (from_tip["tvlqr"], from_tip["rig"])}


def _rig_controller(scenario, tvlqr_settings, rig_settings):
    """tvlqr-rig as the catalog builds it, with the given settings."""
    from dip_swingup.catalog import reference_trajectory, scenario_winding

    nominal = nominal_scenario(scenario)
    dt = float(nominal["control_period"])
    params, tf = scenario_params(nominal), float(nominal["tf"])
    trajectory = reference_trajectory("optimal", tf, params, scenario_winding(nominal))
    design = design_tvlqr(trajectory, dt=dt, settings=tvlqr_settings)
    gain = friction_robust_balance_gain(design, params, tvlqr_settings)
    design = design if gain is None else with_balance_gain(design, gain)
    n = params.n_links
    pos, quant = nominal["position_noise"], nominal["quantization"]
    return RigController(trajectory, design, rig_settings.fitted(tf, dt),
                         delay_steps=int(round(nominal["delay"] / dt)),
                         force_lag=nominal["force_lag"], position_std=[pos[0]] + [pos[1]] * n,
                         quantization=[quant[0]] + [quant[1]] * n)


def _chunk(scenario, variant, seed, trials):
    controller = _rig_controller(scenario, *_dip_variants()[variant])
    return [bool(run_trial(controller, scenario, seed, i).success) for i in trials]


def dip_check(seed: int, trials: int, jobs: int) -> dict:
    """tvlqr-rig on the DIP's lab and harsh: tuned against derived settings."""
    from joblib import Parallel, delayed

    out = {}
    chunks = [c.tolist() for c in np.array_split(np.arange(trials), max(1, 2 * jobs)) if c.size]
    for name in ("lab", "harsh"):
        scenario = load_scenario(name)
        for variant in _dip_variants():
            parts = Parallel(n_jobs=jobs, backend="loky")(
                delayed(_chunk)(scenario, variant, seed, c) for c in chunks)
            successes = sum(sum(p) for p in parts)
            out.setdefault(name, {})[variant] = {"successes": successes, "trials": trials}
            print(f"  dip {name} seed {seed} {variant}: {successes}/{trials}", flush=True)
    return out


def borrowed(scenario_file: Path, pendulum: str, seed: int, trials: int, jobs: int) -> dict:
    """The baseline: the four controllers with the DIP's tuned values unchanged.

    What the by-link-count fallback gave before the rules: each settings class's
    ``derived`` is made the identity while the controllers are built (in this process;
    the built controllers carry their settings to the workers).
    """
    from dip_env.bench import run_trials, summarise
    from dip_swingup.catalog import make_controller

    scenario = load_scenario(scenario_file)
    classes = (TVLQRSettings, AdaptiveSettings, RigSettings)
    saved = {cls: cls.__dict__["derived"] for cls in classes}
    try:
        for cls in classes:
            cls.derived = classmethod(lambda cls, params, reference, tuned: tuned)
        controllers = {name: make_controller(name, scenario) for name in CONTROLLERS}
    finally:
        for cls, method in saved.items():
            cls.derived = method
    out = {}
    for name, controller in controllers.items():
        summary = summarise(run_trials(controller, scenario, trials=trials, seed=seed,
                                       n_jobs=jobs))
        out[name] = {k: _plain(summary[k]) for k in ("successes", "trials", "J_mean",
                                                     "max_force_mean")}
    return {"what": "the DIP's tuned values unchanged (the fallback before the rules)",
            "scenario": str(scenario_file.relative_to(ROOT.parent)), "seed": seed,
            "pendulum": pendulum, "controllers": out}


def derived_values(pendulums) -> dict:
    """Each pendulum's settings and where they came from, for the record."""
    out = {}
    for pendulum in ("dip", *pendulums):
        params = load_pendulum(pendulum if pendulum == "dip" else pendulum_file(pendulum))
        out[pendulum] = {}
        for cls, topic in (*TOPICS, (AdaptiveSettings, "adaptive")):
            settings, origin = settings_with_origin(cls, params, topic)
            out[pendulum][topic] = {"origin": origin, "values": _plain(settings)}
    return out


def _plain(value):
    """Dataclasses, tuples and NumPy numbers as JSON values."""
    import dataclasses

    if dataclasses.is_dataclass(value):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return round(float(value), 6)
    return value


def main(argv=None):
    """Run the benchmark and merge its results into ``--json``."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--seeds", type=int, nargs="+", default=[1000, 0],
                        help="run seeds of the pendulum table (1000: tuning; 0: held out)")
    parser.add_argument("--dip-seeds", type=int, nargs="+", default=[1000],
                        help="run seeds of the DIP check (tuning seeds)")
    parser.add_argument("--only", default=",".join(PENDULUMS),
                        help="comma-separated experiment pendulums")
    parser.add_argument("--scenarios", default=",".join(SCENARIOS))
    parser.add_argument("--no-dip-check", action="store_true")
    parser.add_argument("--no-pendulums", action="store_true")
    parser.add_argument("--borrowed", action="store_true",
                        help="also run the baseline with the DIP's values unchanged (tuning "
                             "seeds only)")
    parser.add_argument("--keep-scenarios", action="store_true",
                        help="run the committed benchmarks/scenarios/<label>-<pendulum>.json as "
                             "they are (the DIP's rate bound) instead of writing them anew")
    parser.add_argument("--json", type=Path, default=RESULTS)
    args = parser.parse_args(argv)

    pendulums = [p for p in args.only.split(",") if p]
    labels = [s for s in args.scenarios.split(",") if s]
    results = json.loads(args.json.read_text()) if args.json.exists() else {}
    command = "python benchmarks/derived_settings.py " + " ".join(
        shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))
    if command not in results.setdefault("commands", []):
        results["commands"].append(command)
    results["derived"] = {**results.get("derived", {}), **derived_values(pendulums)}
    files = ({(p, label): ROOT / "scenarios" / f"{label}-{p}.json"
              for p in pendulums for label in SCENARIOS} if args.keep_scenarios
             else write_scenarios(pendulums))
    table = results.setdefault("pendulums", {})
    if not args.no_pendulums:
        for seed in args.seeds:
            for pendulum in pendulums:
                for label in labels:
                    start = time.time()
                    run = robustness(files[pendulum, label], pendulum_file(pendulum), seed,
                                     args.trials, args.jobs)
                    run["seconds"] = round(time.time() - start, 1)
                    table.setdefault(pendulum, {}).setdefault(label, {})[str(seed)] = run
                    counts = ", ".join(f"{k} {v['successes']}/{v['trials']}"
                                       for k, v in run["controllers"].items())
                    print(f"{pendulum} {label} seed {seed}: {counts}", flush=True)
                    args.json.write_text(json.dumps(results, indent=2) + "\n")
    if args.borrowed:
        base = results.setdefault("borrowed", {})
        for seed in [s for s in args.seeds if s != 0]:
            for pendulum in pendulums:
                for label in labels:
                    run = borrowed(files[pendulum, label], pendulum, seed, args.trials,
                                   args.jobs)
                    base.setdefault(pendulum, {}).setdefault(label, {})[str(seed)] = run
                    counts = ", ".join(f"{k} {v['successes']}/{v['trials']}"
                                       for k, v in run["controllers"].items())
                    print(f"borrowed: {pendulum} {label} seed {seed}: {counts}", flush=True)
                    args.json.write_text(json.dumps(results, indent=2) + "\n")
    if not args.no_dip_check:
        check = results.setdefault("dip_check", {})
        for seed in args.dip_seeds:
            for name, variants in dip_check(seed, args.trials, args.jobs).items():
                for variant, count in variants.items():
                    low, high = wilson_interval(count["successes"], count["trials"])
                    count["wilson_95"] = [round(low, 3), round(high, 3)]
                    check.setdefault(name, {}).setdefault(variant, {})[str(seed)] = count
            args.json.write_text(json.dumps(results, indent=2) + "\n")
    args.json.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
