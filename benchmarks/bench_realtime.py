"""Real time, measured in one run: re-plans against their leads, the fast path against the
direct solve, closed-loop rollouts against the physics floor.

1. **Re-plans.** For every re-planning controller (``tvlqr-adaptive``, ``tvlqr-rig``) on
   every scenario given (default: the DIP's ``realistic`` and ``lab``, the triple's
   ``tip-realistic``), ``--trials`` seeded episodes run one at a time in this process, and
   every background job (identification, prediction, re-plan, design; the rig's delay
   identification) is timed. Printed per job kind: p50, p99 and max wall time, the lead,
   p99 / lead (must be < 1), and how many jobs missed the lead. With ``--realtime`` the
   same trials run again with the jobs on a thread in wall-clock time
   (:func:`dip_env.bench.run_trial`), and the successes of both modes are printed.
2. **The fast path** (``solve(2.2, winding=(1, 1), starts=("inversion",),
   direct_seed=False)``: inversion guess, costate fit, indirect collocation) against the
   200-interval direct Hermite-Simpson IPOPT solve from the same guess, both warm and
   interleaved, medians of ``--repeats``: ms each and the ratio (goal <= 0.1, <= 20 ms).
3. **Rollouts.** ``tvlqr`` and ``tvlqr-kf`` on ``realistic`` in one lockstep batch of
   ``--rollouts`` trials (:func:`dip_env.bench.run_chunk`) against the physics floor: the
   same trials' models stepped the same number of RK4 steps in one ``mj_step(m, d, n)``
   call each. Rollout rate / floor rate per core (goal >= 0.8).

``--pendulum FILE`` carries the re-planning scenarios to another pendulum
(:func:`dip_env.bench.scenario.scaled_scenario`: forces by its weight, times by its time
scale), ``--tf T`` sets their swing-up time; the re-planning controllers then use the settings
derived for that pendulum.

``--load L`` first starts L - 1 processes that keep a core busy (a spinning loop each), so
that the figures are those at a load of about L; the load average is printed.

    .venv/bin/python benchmarks/bench_realtime.py [--trials 20] [--repeats 7] [--load 1]
    .venv/bin/python benchmarks/bench_realtime.py --load 2 --only replan
    .venv/bin/python benchmarks/bench_realtime.py --only replan --trials 10 \
        --pendulum benchmarks/pendulums/tiny_dip.yaml --scenarios realistic
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import statistics
import time

import mujoco
import numpy as np

from controllers.optimal.direct import solve_direct
from controllers.optimal.inversion import solve_inversion
from controllers.optimal.swingup import solve
from dip_env.bench import (env_kwargs, load_scenario, run_chunk, run_trial, trial_scales,
                           trial_scenario)
from dip_env.bench.scenario import episode_steps, scaled_scenario
from dip_env.env import DIPSwingUpEnv
from dip_swingup.catalog import make_controller

REPLANNERS = ("tvlqr-adaptive", "tvlqr-rig")
PARTS = ("replan", "fastpath", "rollouts")


def _spin():
    while True:
        pass


def replan_times(name: str, scenario: dict, trials: int, realtime: bool = False):
    """Every background job's wall time (s) by kind, the lead (s), late jobs and successes."""
    controller = make_controller(name, scenario)
    by_kind, late, successes = {}, 0, 0
    for i in range(trials):
        result = run_trial(controller, scenario, 0, i, realtime=realtime)
        successes += result.success
        late += result.background_late
        for job in controller.background_jobs():
            by_kind.setdefault(job.name, []).append(job.seconds)
    return by_kind, float(controller.background_lead), late, successes


def replan_scenario(name: str, pendulum: str | None = None, tf: float | None = None) -> dict:
    """Scenario ``name``, its swing-up time set to ``tf`` and carried to ``pendulum`` (a file)
    where given."""
    scenario = load_scenario(name)
    if tf is not None:
        scenario = {**scenario, "tf": float(tf)}
    return scenario if pendulum is None else scaled_scenario(scenario, pendulum)


def report_replans(scenarios, trials, realtime, pendulum=None, tf=None):
    where = "" if pendulum is None else f", carried to {pendulum}"
    where += "" if tf is None else f", t_f = {tf} s"
    print(f"\n1. Re-plans: {trials} trials each, one at a time in this process{where}")
    print(f"{'controller':>15} {'scenario':>14} {'job':>7} {'n':>4} {'p50 ms':>7} {'p99 ms':>7} "
          f"{'max ms':>7} {'lead ms':>7} {'p99/lead':>8} {'late':>5}")
    worst = 0.0
    for scenario_name in scenarios:
        scenario = replan_scenario(scenario_name, pendulum, tf)
        for name in REPLANNERS:
            by_kind, lead, late, successes = replan_times(name, scenario, trials)
            for kind, seconds in by_kind.items():
                s = np.array(seconds) * 1e3
                p99 = float(np.percentile(s, 99))
                worst = max(worst, p99 / (lead * 1e3))
                print(f"{name:>15} {scenario_name:>14} {kind:>7} {s.size:>4} "
                      f"{np.percentile(s, 50):>7.1f} {p99:>7.1f} {s.max():>7.1f} "
                      f"{lead * 1e3:>7.0f} {p99 / (lead * 1e3):>8.2f} "
                      f"{int(np.sum(s > lead * 1e3)):>5}")
            line = f"{'':>15} {'':>14} successes {successes}/{trials} deterministic"
            if realtime:
                _, _, late_rt, successes_rt = replan_times(name, scenario, trials, realtime=True)
                line += f", {successes_rt}/{trials} in real time ({late_rt} jobs late)"
            print(line)
    print(f"   worst p99 / lead: {worst:.2f} (goal < 1)")


def report_fast_path(repeats):
    guess = solve_inversion(2.2)
    fast = lambda: solve(2.2, winding=(1, 1), starts=("inversion",), direct_seed=False)  # noqa: E731
    direct = lambda: solve_direct(2.2, guess=guess, n_intervals=200)  # noqa: E731
    first = fast()
    direct()  # builds the NLPs and compiles the functions
    times = {"fast path": [], "direct, 200 intervals": []}
    for _ in range(repeats):
        for label, fn in (("fast path", fast), ("direct, 200 intervals", direct)):
            start = time.perf_counter()
            fn()
            times[label].append(time.perf_counter() - start)
    fast_ms = statistics.median(times["fast path"]) * 1e3
    direct_ms = statistics.median(times["direct, 200 intervals"]) * 1e3
    print(f"\n2. The fast path at t_f = 2.2 s, winding (1, 1): J = {first.cost:.4f} N^2 s, "
          f"residual {first.max_residual:.1e}; medians of {repeats}, warm, interleaved")
    print(f"   fast path {fast_ms:.1f} ms, direct (200 intervals) {direct_ms:.1f} ms, "
          f"ratio {fast_ms / direct_ms:.3f} (goal <= 0.1 and <= 20 ms)")


def _floor_seconds(scenario, seed, trials):
    """One mj_step(m, d, n) call per trial for the episode's physics steps, zero control."""
    total = 0.0
    for i in trials:
        sc = trial_scenario(scenario, seed, i)
        env = DIPSwingUpEnv(**env_kwargs(sc, trial_scales(sc, seed, i)))
        env.reset(seed=seed + i)
        m, d = env.model, env.data
        n = episode_steps(sc) * env.n_substeps
        start = time.perf_counter()
        mujoco.mj_step(m, d, n)
        total += time.perf_counter() - start
        env.close()
    return total


def report_rollouts(rollouts, repeats):
    scenario = load_scenario("realistic")
    trials = list(range(rollouts))
    print(f"\n3. Rollouts on realistic: one lockstep batch of {rollouts} trials, medians of "
          f"{repeats}, against one mj_step(m, d, n) call per trial")
    floor = statistics.median(_floor_seconds(scenario, 0, trials) for _ in range(repeats))
    for name in ("tvlqr", "tvlqr-kf"):
        controller = make_controller(name, scenario)
        run_chunk(controller, scenario, 0, trials[:2])  # warm
        seconds = []
        for _ in range(repeats):
            start = time.perf_counter()
            run_chunk(controller, scenario, 0, trials, batch_size=rollouts)
            seconds.append(time.perf_counter() - start)
        rollout = statistics.median(seconds)
        print(f"   {name:>9}: {rollout / rollouts * 1e3:6.2f} ms per rollout, floor "
              f"{floor / rollouts * 1e3:6.2f} ms: {floor / rollout:.2f} of the floor "
              f"(goal >= 0.8)")


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--trials", type=int, default=20, help="re-planning trials (default 20)")
    parser.add_argument("--scenarios", default="realistic,lab,tip-realistic")
    parser.add_argument("--pendulum", metavar="FILE",
                        help="carry the re-planning scenarios to this pendulum")
    parser.add_argument("--tf", type=float, help="the re-planning scenarios' swing-up time (s)")
    parser.add_argument("--realtime", action="store_true",
                        help="also run the re-planning trials in real time")
    parser.add_argument("--repeats", type=int, default=7, help="timing repeats (default 7)")
    parser.add_argument("--rollouts", type=int, default=32, help="trials per batch (default 32)")
    parser.add_argument("--load", type=int, default=1,
                        help="run at a load of about this many busy processes (default 1)")
    parser.add_argument("--only", choices=PARTS, action="append",
                        help="run only these parts (repeatable)")
    args = parser.parse_args()
    parts = args.only or PARTS
    busy = [multiprocessing.Process(target=_spin, daemon=True) for _ in range(args.load - 1)]
    for p in busy:
        p.start()
    try:
        time.sleep(1.0 if busy else 0.0)
        print(f"load average before: {os.getloadavg()[0]:.2f} (with {len(busy)} busy processes)")
        if "replan" in parts:
            report_replans([s.strip() for s in args.scenarios.split(",")], args.trials,
                           args.realtime, args.pendulum, args.tf)
        if "fastpath" in parts:
            report_fast_path(args.repeats)
        if "rollouts" in parts:
            report_rollouts(args.rollouts, args.repeats)
        print(f"\nload average after: {os.getloadavg()[0]:.2f}")
    finally:
        for p in busy:
            p.terminate()


if __name__ == "__main__":
    main()
