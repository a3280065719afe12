"""Cost of one ``DIPSwingUp-v0`` step against the physics it contains and against Gymnasium's IDP.

Prints, from one run on this machine (median over repeats, microseconds per
control step of 0.01 s = 10 RK4 substeps of 1 ms):

* physics: ``mujoco.mj_step(model, data, nstep=10)`` on our model;
* ours: ``env.step`` of ``gym.make("DIPSwingUp-v0")`` (wrappers included, as users get it);
* ours, unwrapped: ``env.unwrapped.step`` (for reference);
* IDP-v5: ``gym.make("InvertedDoublePendulum-v5", frame_skip=10)`` with its model set to
  RK4 and a 1 ms timestep, i.e. the same substeps and integrator;
* the ratios ours / physics (target <= 1.25) and ours / IDP-v5 (target <= 1).

Run: ``python benchmarks/bench_env_step.py [--steps 2000] [--repeats 7]``.
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import mujoco
import numpy as np

import dip_env  # noqa: F401  (registers DIPSwingUp-v0)

BLOCK = 200  # steps between resets; resets are outside the timed region


def _actions(low, high, count, seed=0):
    """A fixed, bounded, smooth-ish action sequence (float32 arrays of shape (1,))."""
    rng = np.random.default_rng(seed)
    t = np.arange(count)
    values = 0.3 * np.sin(0.05 * t) + 0.1 * rng.uniform(-1.0, 1.0, count)
    scaled = low + (values + 1.0) * 0.5 * (high - low)
    return [np.array([v], dtype=np.float32) for v in scaled]


def env_block(env, seed=0):
    """A function timing ``BLOCK`` calls of ``env.step`` after a reset (seconds)."""
    low, high = float(env.action_space.low[0]), float(env.action_space.high[0])
    actions = _actions(low, high, BLOCK, seed)
    step = env.step
    env.reset(seed=seed)

    def run():
        env.reset()
        start = time.perf_counter()
        for action in actions:
            step(action)
        return time.perf_counter() - start
    return run


def physics_block(model, nstep, seed=0):
    """A function timing ``BLOCK`` calls of ``mj_step(model, data, nstep)`` (seconds)."""
    data = mujoco.MjData(model)
    rng = np.random.default_rng(seed)
    ctrl = 0.3 * rng.uniform(-1.0, 1.0, BLOCK) * float(model.actuator_ctrlrange[0, 1])
    start_qpos = rng.uniform(-0.01, 0.01, model.nq)

    def run():
        mujoco.mj_resetData(model, data)
        data.qpos[:] = start_qpos
        start = time.perf_counter()
        for u in ctrl:
            data.ctrl[0] = u
            mujoco.mj_step(model, data, nstep=nstep)
        return time.perf_counter() - start
    return run


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000, help="steps per repeat")
    parser.add_argument("--repeats", type=int, default=7, help="repeats (the median is printed)")
    args = parser.parse_args(argv)

    ours = gym.make("DIPSwingUp-v0")
    base = ours.unwrapped
    nstep = base.n_substeps
    timestep = float(base.model.opt.timestep)
    assert base.model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4

    idp = gym.make("InvertedDoublePendulum-v5", frame_skip=nstep)
    idp_base = idp.unwrapped
    idp_base.model.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    idp_base.model.opt.timestep = timestep
    assert abs(idp_base.dt - base.dt) < 1e-12, (idp_base.dt, base.dt)

    blocks = {
        "physics": physics_block(base.model, nstep),
        "ours": env_block(ours),
        "ours_unwrapped": env_block(base),
        "idp_v5": env_block(idp),
    }
    for run in blocks.values():  # warm-up (the wrappers' first-step checks, caches)
        run()
    # Blocks of the four variants alternate, so that load from other processes on the
    # machine falls on all of them alike.
    results = {name: [] for name in blocks}
    n_blocks = max(1, args.steps // BLOCK)
    for _ in range(args.repeats):
        totals = dict.fromkeys(blocks, 0.0)
        for _ in range(n_blocks):
            for name, run in blocks.items():
                totals[name] += run()
        for name, total in totals.items():
            results[name].append(total / (n_blocks * BLOCK))
    median = {k: statistics.median(v) for k, v in results.items()}

    print(f"one control step = {nstep} RK4 substeps of {timestep * 1e3:g} ms; "
          f"median of {args.repeats} x {n_blocks * BLOCK} steps, interleaved")
    print(f"  {f'physics (mj_step, nstep={nstep})':<34}: {median['physics'] * 1e6:8.2f} us")
    print(f"  ours, env.step via gym.make       : {median['ours'] * 1e6:8.2f} us")
    print(f"  ours, env.unwrapped.step          : {median['ours_unwrapped'] * 1e6:8.2f} us")
    print(f"  InvertedDoublePendulum-v5 step    : {median['idp_v5'] * 1e6:8.2f} us "
          f"(frame_skip={nstep}, RK4, {timestep * 1e3:g} ms)")
    ratio_physics = median["ours"] / median["physics"]
    ratio_idp = median["ours"] / median["idp_v5"]
    print(f"  ratio ours / physics = {ratio_physics:.3f}  (target <= 1.25: "
          f"{'met' if ratio_physics <= 1.25 else 'NOT met'})")
    print(f"  ratio ours / IDP-v5  = {ratio_idp:.3f}  (target <= 1: "
          f"{'met' if ratio_idp <= 1.0 else 'NOT met'})")
    ours.close()
    idp.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
