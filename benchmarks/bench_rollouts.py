"""Closed-loop rollouts per second for every controller: plain loop, lockstep batch, two workers, physics.

The robustness benchmark runs tens of thousands of seeded episodes. This script
measures, in one run and on the same trials of a scenario (``realistic`` by
default), for each controller:

* ``plain``: :func:`dip_env.bench.run_trial` in a loop in this process (one
  episode after another through ``gym.make``, as every run did before lockstep
  batches);
* ``batched``: :func:`dip_env.bench.run_chunk` in this process: the trials stepped
  in lockstep, the controller computing all forces in one call (controllers
  without ``act_batch``, the re-planning and RL ones, run one by one there);
* ``loky xJ, per trial``: :func:`dip_env.bench.run_trials` with ``n_jobs=J``
  and the controller's batch methods hidden, which is what ``--jobs J`` did before;
* ``loky xJ``: the same call as it runs now (batched inside each worker);
* ``physics``: the MuJoCo physics of the same episodes alone: each trial's model,
  reset state and recorded applied forces and pulses replayed through ``mj_step``
  one control period at a time. The replay ends in exactly the closed loop's final
  states (checked), so it is the physics those rollouts paid for; its time is
  the limit a rollout can approach.

Every result of every mode must equal the plain loop's, trial for trial, or the
script stops. Timings are medians over ``--repeats`` repeats, the modes
interleaved within each repeat; the load average is printed with them. The
loky workers are started before timing (``--jobs`` reuses them across calls).

Last, the full criteria sweep (``dip-swingup robustness --criteria all`` with the
given controllers and ``--trials``) is estimated from these rates, before (loky
per trial) and now (loky batched); its scenarios are variants of ``nominal``, not
of this scenario, so the estimate is indicative.

Run: ``python benchmarks/bench_rollouts.py [--trials 32] [--repeats 3] [--jobs 2]
[--controllers tvlqr,tvlqr-kf,...] [--scenario realistic]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import time

import mujoco
import numpy as np

from dip_swingup.catalog import CONTROLLER_NAMES, make_controller
from dip_env.bench import DEFAULT_BATCH_SIZE, run_chunk, supports_batch
from dip_env.env import DIPSwingUpEnv
from dip_env.bench import (CRITERIA, env_kwargs, load_scenario, run_trial, run_trials,
                           trial_pulse, trial_scales)


class PerTrial:
    """A controller with its batch methods hidden: the harness runs it one episode at a time."""

    def __init__(self, controller):
        self.controller = controller

    def reset(self):
        self.controller.reset()

    def act(self, t, observation):
        return self.controller.act(t, observation)


def _fields(results):
    return np.array([dataclasses.astuple(r) for r in results], float)


def _physics_replay(scenario, seed, trials, records):
    """Seconds of mj_step for the recorded episodes, and their final true states."""
    dt = scenario["control_period"]
    setups = []
    for i in trials:
        env = DIPSwingUpEnv(**env_kwargs(scenario, trial_scales(scenario, seed, i)))
        env.reset(seed=seed + i)
        force, start, end = trial_pulse(scenario, seed, i)
        forces = [r[2] for r in records[i]]
        pulses = [force if force and start <= k * dt < end else 0.0 for k in range(len(forces))]
        setups.append((env, forces, pulses))
    elapsed = 0.0
    finals = []
    for env, forces, pulses in setups:
        model, data, nsub = env.model, env.data, env.n_substeps
        ctrl, qfrc = data.ctrl, data.qfrc_applied
        step = mujoco.mj_step
        start = time.perf_counter()
        for u, p in zip(forces, pulses):
            ctrl[0] = u
            qfrc[0] = p
            step(model, data, nstep=nsub)
        elapsed += time.perf_counter() - start
        finals.append(env.state())
    return elapsed, np.array(finals)


def _model_build_seconds(scenario, seed, trials):
    start = time.perf_counter()
    for i in trials:
        DIPSwingUpEnv(**env_kwargs(scenario, trial_scales(scenario, seed, i)))
    return (time.perf_counter() - start) / len(trials)


def _sweep_rollouts(n_trials):
    return sum(len(levels) for _, levels in CRITERIA.values()) * n_trials


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="realistic")
    parser.add_argument("--controllers", default=",".join(CONTROLLER_NAMES))
    parser.add_argument("--trials", type=int, default=DEFAULT_BATCH_SIZE)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--sweep-trials", type=int, default=20,
                        help="trials per level of the estimated full sweep (default 20)")
    args = parser.parse_args(argv)
    if args.trials < 1 or args.repeats < 1 or args.jobs < 2:
        parser.error("--trials and --repeats must be at least 1, --jobs at least 2")

    scenario = load_scenario(args.scenario)
    seed = 0
    trials = list(range(args.trials))
    steps = int(round((scenario["tf"] + scenario["hold_seconds"]) / scenario["control_period"]))
    print(f"{args.trials} closed-loop rollouts per mode of the {scenario['name']!r} scenario "
          f"({steps} control steps each), {os.cpu_count()} CPUs, {args.repeats} interleaved repeats, "
          f"medians; lockstep batches of {DEFAULT_BATCH_SIZE}")
    print(f"load average at start: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} "
          f"{os.getloadavg()[2]:.2f}")
    build = _model_build_seconds(scenario, seed, trials[:8])
    print(f"building one trial's model (MJCF compile, in every mode but physics): {build * 1e3:.1f} ms")
    # Start the loky workers once; run_trials reuses them.
    run_trials(PerTrial(make_controller("feedforward", scenario)), scenario, trials=args.jobs,
               seed=99, n_jobs=args.jobs)

    rows = {}
    for name in [c.strip() for c in args.controllers.split(",") if c.strip()]:
        try:
            controller = make_controller(name, scenario)
        except ImportError as exc:  # the rl extra is optional
            print(f"{name}: skipped ({exc})")
            continue
        run_trial(controller, scenario, 99, 0)  # warm-up: imports, lazily loaded policies
        batching = supports_batch(controller)
        modes = {
            "plain": lambda: [run_trial(controller, scenario, seed, i) for i in trials],
            "loky_per_trial": lambda: run_trials(PerTrial(controller), scenario, trials=args.trials,
                                                 seed=seed, n_jobs=args.jobs),
            "loky": lambda: run_trials(controller, scenario, trials=args.trials, seed=seed,
                                       n_jobs=args.jobs),
        }
        if batching:
            modes["batched"] = lambda: run_chunk(controller, scenario, seed, trials)
        records = {}
        for i in trials:
            records[i] = []
            run_trial(controller, scenario, seed, i, record=records[i])
        expected_final = np.array([records[i][-1][1] for i in trials])
        reference = None
        times = {mode: [] for mode in [*modes, "physics"]}
        order = [*modes, "physics"]
        for repeat in range(args.repeats):
            for mode in order[repeat % len(order):] + order[:repeat % len(order)]:
                if mode == "physics":
                    elapsed, finals = _physics_replay(scenario, seed, trials, records)
                    if not np.array_equal(finals, expected_final):
                        raise SystemExit(f"{name}: the physics replay does not end in the closed "
                                         f"loop's states")
                    times["physics"].append(elapsed)
                    continue
                start = time.perf_counter()
                results = modes[mode]()
                times[mode].append(time.perf_counter() - start)
                if reference is None:
                    reference = _fields(results)
                elif not np.array_equal(reference, _fields(results), equal_nan=True):
                    raise SystemExit(f"{name}: {mode} results differ from the other modes")
        rows[name] = {mode: statistics.median(v) / args.trials for mode, v in times.items()}
        rows[name]["batching"] = batching
        print(f"  {name}: done ({'batched' if batching else 'per trial'}), "
              f"load {os.getloadavg()[0]:.2f}", flush=True)

    print()
    header = (f"{'controller':>16} | {'plain':>14} | {'batched':>14} | {f'loky x{args.jobs}, per trial':>20} | "
              f"{f'loky x{args.jobs}':>14} | {'physics':>14} | physics share: plain, batched")
    print(header)
    print("-" * len(header))
    for name, r in rows.items():
        def cell(mode, width=14):
            if mode not in r:
                return f"{'(per trial)':>{width}}"
            return f"{1 / r[mode]:6.2f} /s {r[mode] * 1e3:4.0f}ms".rjust(width)
        share_b = f"{r['physics'] / r['batched']:.0%}" if "batched" in r else "-"
        print(f"{name:>16} | {cell('plain')} | {cell('batched')} | {cell('loky_per_trial', 20)} | "
              f"{cell('loky')} | {cell('physics')} | {r['physics'] / r['plain']:.0%}, {share_b}")
    print("\n(rollouts/s and ms per rollout; 'physics share' = physics time / rollout time, "
          "the issue's goal is >= 70% batched on one core for tvlqr and tvlqr-kf)")
    for name, r in rows.items():
        if "batched" in r:
            print(f"  {name}: batched / plain {r['plain'] / r['batched']:.2f}x, "
                  f"loky x{args.jobs} / plain {r['plain'] / r['loky']:.2f}x, "
                  f"loky x{args.jobs} now / before {r['loky_per_trial'] / r['loky']:.2f}x")
    n = _sweep_rollouts(args.sweep_trials)
    before = sum(n * r["loky_per_trial"] for r in rows.values())
    after = sum(n * r["loky"] for r in rows.values())
    print(f"\nfull sweep estimate ({n} rollouts per controller x {len(rows)} controllers = {n * len(rows)}, "
          f"--jobs {args.jobs}): before {before / 60:.1f} min, now {after / 60:.1f} min "
          f"({before / after:.2f}x)")
    print(f"load average at end: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f}")


if __name__ == "__main__":
    main()
