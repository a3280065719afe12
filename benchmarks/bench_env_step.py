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


def time_env_steps(env, steps, seed=0):
    """Mean seconds per ``env.step`` over ``steps`` steps, in blocks between resets."""
    low, high = float(env.action_space.low[0]), float(env.action_space.high[0])
    actions = _actions(low, high, steps, seed)
    step = env.step
    elapsed = 0.0
    done = 0
    env.reset(seed=seed)
    while done < steps:
        block = actions[done:done + BLOCK]
        start = time.perf_counter()
        for action in block:
            step(action)
        elapsed += time.perf_counter() - start
        done += len(block)
        env.reset()
    return elapsed / steps


def time_physics(model, data, nstep, steps, reset_state):
    """Mean seconds per ``mj_step(model, data, nstep)`` from the env's typical states."""
    elapsed = 0.0
    done = 0
    rng = np.random.default_rng(0)
    while done < steps:
        reset_state()
        count = min(BLOCK, steps - done)
        ctrl = rng.uniform(-0.3, 0.3, count) * float(model.actuator_ctrlrange[0, 1])
        start = time.perf_counter()
        for u in ctrl:
            data.ctrl[0] = u
            mujoco.mj_step(model, data, nstep=nstep)
        elapsed += time.perf_counter() - start
        done += count
    return elapsed / steps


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

    physics_model, physics_data = base.model, mujoco.MjData(base.model)

    def reset_physics():
        mujoco.mj_resetData(physics_model, physics_data)
        physics_data.qpos[:] = np.random.default_rng(1).uniform(-0.01, 0.01, physics_model.nq)

    results = {"physics": [], "ours": [], "ours_unwrapped": [], "idp_v5": []}
    time_env_steps(ours, 200)  # warm-up (first-step checks of the wrappers, caches)
    time_env_steps(idp, 200)
    for r in range(args.repeats):
        results["physics"].append(time_physics(physics_model, physics_data, nstep, args.steps,
                                               reset_physics))
        results["ours"].append(time_env_steps(ours, args.steps, seed=r))
        results["ours_unwrapped"].append(time_env_steps(base, args.steps, seed=r))
        results["idp_v5"].append(time_env_steps(idp, args.steps, seed=r))
    median = {k: statistics.median(v) for k, v in results.items()}

    print(f"one control step = {nstep} RK4 substeps of {timestep * 1e3:g} ms; "
          f"median of {args.repeats} x {args.steps} steps")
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
