"""Closed-loop rollouts in lockstep: B seeded trials stepped together, one controller call a step.

:func:`~dip_env.bench.rollout.run_trial` runs one episode through ``gym.make``;
per control step it pays for the wrappers, the ``info`` dictionary and the reward,
and the controller pays for its small NumPy calls once per trial. With a physics
step of a few tens of microseconds, that overhead is a large part of a rollout.

:func:`run_batch` runs B trials of one scenario at once. Each trial has its own
``DIPSwingUpEnv`` (its perturbed model, its ``MjData``, its seeded ``np_random``
and its push), reset exactly as :func:`~dip_env.bench.rollout.run_trial` resets
it; trials with the same parameters share one compiled model
(:meth:`~dip_env.env.DIPSwingUpEnv.spawn`). Per control period a
:class:`~dip_env.protocols.BatchController` computes the B forces in one call, and
each running trial takes its force through the environment's own step core,
:meth:`~dip_env.env.DIPSwingUpEnv.advance` (the step without its reward), so the
physics, noise, delay and push are the environment's by construction. The
episodes are scored by :func:`~dip_env.bench.rollout.score_trial`, as
``run_trial``'s are: the result, trial for trial, equals ``run_trial``'s to the
last bit (``tests/test_batch.py`` checks every field and the recorded states).
"""

from __future__ import annotations

import numbers
from typing import Sequence

import numpy as np

from dip_env.bench.rollout import TrialResult, score_trial
from dip_env.bench.scenario import (env_kwargs, episode_steps, has_ranges, trial_pulse,
                                    trial_scales, window_steps)
from dip_env.env import DIPSwingUpEnv
from dip_env.protocols import BatchController

__all__ = ["DEFAULT_BATCH_SIZE", "run_batch", "supports_batch", "batchable_scenario"]

#: Trials stepped together by :func:`~dip_env.bench.runner.run_chunk`. Past a few dozen
#: the per-step cost of the controller's array operations is spread thin; more only
#: delays the progress bar.
DEFAULT_BATCH_SIZE = 32


def batchable_scenario(scenario: dict) -> bool:
    """Whether a scenario's trials are stepped in lockstep.

    The lockstep path shares one set of realism settings among its trials and
    measures rates with a sensor; a family (settings drawn per trial) or rates
    differenced from the encoders (or none) run trial by trial instead, with the
    same results.

    Parameters
    ----------
    scenario : dict
        A validated scenario.

    Returns
    -------
    bool
    """
    return not has_ranges(scenario) and scenario["rate_measurement"] == "sensor"


def supports_batch(controller) -> bool:
    """Whether a controller can be stepped in lockstep.

    It must have ``reset_batch`` and ``act_batch``
    (:class:`~dip_env.protocols.BatchController`); one that has them but cannot
    batch in some configuration says so with a false ``batchable`` attribute.

    Parameters
    ----------
    controller : object

    Returns
    -------
    bool
    """
    return isinstance(controller, BatchController) and bool(getattr(controller, "batchable", True))


def _trial_indices(trials) -> list[int]:
    out = []
    for i in trials:
        if isinstance(i, bool) or not isinstance(i, numbers.Integral) or i < 0:
            raise ValueError(f"trial indices must be non-negative integers, got {i!r}")
        out.append(int(i))
    if not out:
        raise ValueError("no trials given")
    return out


def _trial_envs(scenario: dict, seed: int, trials: list[int]):
    """The reset environment of each trial and its first observation."""
    # Trials with the same parameters (every trial when there is no spread) share one
    # compiled model: the compile is a sizeable part of a rollout.
    compiled: dict[str, DIPSwingUpEnv] = {}
    envs, first = [], []
    for i in trials:
        kwargs = env_kwargs(scenario, trial_scales(scenario, seed, i))
        key = repr(sorted(kwargs.items()))
        env = compiled[key].spawn() if key in compiled else DIPSwingUpEnv(**kwargs)
        compiled.setdefault(key, env)
        obs, _ = env.reset(seed=seed + i, options={"push": trial_pulse(scenario, seed, i)})
        envs.append(env)
        first.append(obs)
    return envs, first


def run_batch(controller, scenario: dict, seed: int, trials: Sequence[int], *,
              records: dict | None = None) -> list[TrialResult]:
    """Seeded episodes of a batching controller on a scenario, stepped in lockstep.

    Parameters
    ----------
    controller : BatchController
        Has ``reset_batch(B)`` and ``act_batch(t, observations (B, 3N+2)) -> (B,)``.
    scenario : dict
        A validated scenario.
    seed : int
        Run seed; trial i resets its environment with ``seed + i``.
    trials : sequence of int
        The B trial indices.
    records : dict, optional
        When given, ``records[i]`` becomes the list of ``(t, true state, applied
        force)`` of every step of trial i, as ``run_trial(record=...)`` gives.

    Returns
    -------
    list of TrialResult
        In the order of ``trials``, equal to ``run_trial``'s for each.

    Raises
    ------
    ValueError
        If the controller cannot batch, a trial index is not a non-negative integer,
        or ``act_batch`` returns the wrong shape or a non-finite force for a running trial.
    """
    if not supports_batch(controller):
        raise ValueError(f"{type(controller).__name__} has no reset_batch/act_batch; "
                         f"run it with dip_env.bench.run_trial")
    if not batchable_scenario(scenario):
        raise ValueError(f"scenario {scenario['name']!r} draws its settings per trial or has no "
                         "rate sensor; run it with dip_env.bench.run_trial")
    trials = _trial_indices(trials)
    envs, observations = _trial_envs(scenario, seed, trials)
    B, dt, steps = len(trials), scenario["control_period"], episode_steps(scenario)
    advance = [env.advance for env in envs]
    states = [[] for _ in trials]
    applied = [[] for _ in trials]
    terminated = [False] * B
    running = list(range(B))
    controller.reset_batch(B)
    for k in range(steps):
        # A fresh array: the controller may keep what it is given.
        observation = np.array(observations)
        forces = np.asarray(controller.act_batch(k * dt, observation), dtype=float)
        if forces.shape != (B,):
            raise ValueError(f"{type(controller).__name__}.act_batch returned shape {forces.shape} "
                             f"for {B} trials; expected ({B},)")
        # run_trial hands the environment a float32 action, which must be finite.
        with np.errstate(over="ignore"):
            forces = forces.astype(np.float32).astype(float)
        if not np.all(np.isfinite(forces[running])):
            bad = [trials[b] for b in running if not np.isfinite(forces[b])]
            raise ValueError(f"action must be finite: {type(controller).__name__}.act_batch "
                             f"returned a non-finite force at t = {k * dt:.4f} s in trials {bad}")
        force_list = forces.tolist()
        # Finished trials are not stepped: their rows stay as they ended.
        ended = False
        for b in running:
            obs, state, _, u, _, done = advance[b](force_list[b])
            observations[b] = obs
            states[b].append(state)
            applied[b].append(u)
            if done:
                terminated[b] = ended = True
        if ended:
            running = [b for b in running if not terminated[b]]
            if not running:
                break

    window = window_steps(scenario)
    out = []
    for b, trial in enumerate(trials):
        out.append(score_trial(states[b], applied[b], terminated=terminated[b], steps=steps,
                               window=window, dt=dt,
                               track=float(envs[b].params.track_half_length)))
        if records is not None:
            records[trial] = [(j * dt + dt, x.copy(), u)
                              for j, (x, u) in enumerate(zip(states[b], applied[b]))]
    return out
