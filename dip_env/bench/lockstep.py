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
the environments' step core, :meth:`~dip_env.env.DIPSwingUpEnv.advance` (the step
without its reward), runs for all of them at once: its clipping, delay, actuator
noise, push and measurement on (B, ...) arrays, and the period's substeps of every
trial, each on its own model, in one MuJoCo call (``mujoco.batch.Batch``; one
``mj_step`` per trial with a MuJoCo older than 4.2). The episodes are scored by
:func:`~dip_env.bench.rollout.score_trial`, as ``run_trial``'s are: the result,
trial for trial, equals ``run_trial``'s to the last bit (``tests/test_batch.py``
checks every field and the recorded states, and the batched step core against
``advance`` step for step).
"""

from __future__ import annotations

import math
import numbers
from typing import Sequence

import mujoco
import numpy as np

try:  # MuJoCo 4.2 and later: many simulations stepped in one call
    from mujoco.batch import Batch as _MjBatch
except ImportError:  # before: one mj_step call per trial
    _MjBatch = None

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


class _LockstepPhysics:
    """:meth:`DIPSwingUpEnv.advance` for B reset environments of one scenario, over the batch.

    The arithmetic of ``advance`` (clip, delay, actuator noise, push, substeps,
    measurement) done once per control period on (B, ...) arrays instead of once per
    trial in Python. The physics of a period is one call for the batch: a
    ``mujoco.batch.Batch`` on the trials' own models (MuJoCo 4.2 and later), which
    steps each simulation as ``mj_step`` steps its ``MjData``, bit for bit; with an
    older MuJoCo, one ``mj_step`` of the period's substeps per trial. (With the batch,
    the environments' ``MjData`` no longer follow the episodes: it holds their
    states.) Each environment's random draws are taken from its own generator right
    after its reset, the whole episode's at once: a generator gives the same normals
    in one call of n as in n calls of one, so every trial draws exactly the noise its
    ``advance`` would (action noise, then the measurement noise, step after step).
    ``tests/test_batch.py`` checks all this against ``advance`` step for step with
    every realism setting on, both ways of stepping; a change to ``advance`` needs
    the same change here.
    """

    def __init__(self, envs, steps: int):
        first = envs[0]
        shared = ("n_substeps", "dt", "action_delay", "action_noise", "rate_measurement")
        for env in envs[1:]:
            if (any(getattr(env, a) != getattr(first, a) for a in shared)
                    or not np.array_equal(env.obs_noise, first.obs_noise)
                    or not np.array_equal(env.obs_quantization, first.obs_quantization)):
                raise ValueError("the lockstep trials must share their realism settings")
        if first.rate_measurement != "sensor":
            raise ValueError("the lockstep physics measures rates with a sensor only")
        B, nq = len(envs), first.n_links + 1
        self._n_links, self._nq = first.n_links, nq
        self._dt, self._substeps = first.dt, first.n_substeps
        self._models = [env.model for env in envs]
        self._datas = [env.data for env in envs]
        self._ctrl = [env.data.ctrl for env in envs]
        self._qfrc = [env.data.qfrc_applied for env in envs]
        self._qpos_views = [env.data.qpos for env in envs]
        self._qvel_views = [env.data.qvel for env in envs]
        self._limit = np.array([float(env.params.force_limit) for env in envs])
        self._track = np.array([float(env.params.track_half_length) for env in envs])
        self._delay = np.zeros((first.action_delay, B))
        self._delay_index = 0
        self._action_noise = first.action_noise
        self._obs_noise = first.obs_noise.copy()
        self._noisy = bool(np.any(self._obs_noise > 0.0))
        self._quantized = np.flatnonzero(first.obs_quantization > 0.0)
        self._resolution = first.obs_quantization[self._quantized]
        pushes = [env.push or (0.0, math.inf, -math.inf) for env in envs]
        self._pushed = any(env.push is not None for env in envs)
        self._push_force, self._push_start, self._push_end = (np.array(v) for v in zip(*pushes))
        width = (1 if self._action_noise else 0) + (2 * nq if self._noisy else 0)
        # (B, steps, width): period k's draws are noise[:, k].
        self._noise = (np.array([env.np_random.standard_normal((steps, width)) for env in envs])
                       if width else None)
        self._qpos = np.array(self._qpos_views)
        self._qvel = np.array(self._qvel_views)
        self._sims = None
        if _MjBatch is not None:
            self._sims = _MjBatch(first.model, B, nthread=1)  # nthread=1: this thread only
            self._sims.set_models(self._models)
            spec = int(mujoco.mjtState.mjSTATE_INTEGRATION)
            for b, env in enumerate(envs):
                mujoco.mj_getState(env.model, env.data, self._sims.state[b], spec)
            self._ctrl_rows = self._sims.bind("ctrl")[:, 0]
            self._qfrc_rows = self._sims.bind("qfrc_applied")[:, 0]
            self._qpos, self._qvel = self._sims.bind("qpos"), self._sims.bind("qvel")

    def advance(self, k: int, forces: np.ndarray, running: list[int]):
        """Period k of the running trials, with the finite forces (B,) (N) of every trial.

        Returns the observations (B, 3N+2), true states (B, 2(N+1)) and applied forces
        (B,) after the period, and whether each trial's cart left the track (B,); the
        rows of trials not running are not meaningful.
        """
        limit = self._limit
        commanded = np.minimum(np.maximum(forces, -limit), limit)
        applied = commanded
        if self._delay.shape[0]:
            i = self._delay_index
            applied = self._delay[i].copy()
            self._delay[i] = commanded
            self._delay_index = (i + 1) % self._delay.shape[0]
        noise = self._noise[:, k] if self._noise is not None else None
        if self._action_noise:
            applied = applied + self._action_noise * noise[:, 0]
            applied = np.minimum(np.maximum(applied, -limit), limit)
        if self._pushed:
            t = k * self._dt
            pushes = np.where((self._push_start <= t) & (t < self._push_end),
                              self._push_force, 0.0)
        if self._sims is not None:
            self._ctrl_rows[:] = applied
            if self._pushed:
                self._qfrc_rows[:] = pushes
            self._sims.step(None if len(running) == len(applied) else running, self._substeps)
        else:
            self._step_one_by_one(applied.tolist(), pushes.tolist() if self._pushed else None,
                                  running)
        qpos, qvel = self._qpos, self._qvel
        n, nq = self._n_links, self._nq
        state = np.empty((len(applied), 2 * nq))
        state[:, 0] = qpos[:, 0]
        np.cumsum(qpos[:, 1:], axis=1, out=state[:, 1:nq])
        state[:, nq] = qvel[:, 0]
        np.cumsum(qvel[:, 1:], axis=1, out=state[:, nq + 1:])
        if self._noisy:
            measured = state + self._obs_noise * noise[:, -2 * nq:]
        else:
            measured = state.copy()
        if self._quantized.size:
            q = self._resolution
            measured[:, self._quantized] = np.round(measured[:, self._quantized] / q) * q
        # math.sin and math.cos, as advance: NumPy's may be other implementations.
        angles = measured[:, 1:nq].ravel().tolist()
        obs = np.empty((len(applied), 3 * n + 2))
        obs[:, 0] = measured[:, 0]
        obs[:, 1:1 + n] = np.reshape(list(map(math.sin, angles)), (-1, n))
        obs[:, 1 + n:1 + 2 * n] = np.reshape(list(map(math.cos, angles)), (-1, n))
        obs[:, 1 + 2 * n:] = measured[:, nq:]
        return obs, state, applied, np.abs(qpos[:, 0]) > self._track

    def _step_one_by_one(self, applied: list, pushes: list | None, running: list[int]):
        step, substeps = mujoco.mj_step, self._substeps
        models, datas, ctrl, qfrc = self._models, self._datas, self._ctrl, self._qfrc
        qpos, qvel = self._qpos, self._qvel
        qpos_views, qvel_views = self._qpos_views, self._qvel_views
        for b in running:
            ctrl[b][0] = applied[b]
            if pushes is not None:
                qfrc[b][0] = pushes[b]
            step(models[b], datas[b], substeps)
            qpos[b] = qpos_views[b]
            qvel[b] = qvel_views[b]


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
    physics = _LockstepPhysics(envs, steps)
    observation = np.array(observations)
    states, applied = [], []
    lengths, terminated = [steps] * B, [False] * B
    running, stopped = list(range(B)), []
    active = np.ones(B, bool)
    controller.reset_batch(B)
    for k in range(steps):
        forces = np.asarray(controller.act_batch(k * dt, observation), dtype=float)
        if forces.shape != (B,):
            raise ValueError(f"{type(controller).__name__}.act_batch returned shape {forces.shape} "
                             f"for {B} trials; expected ({B},)")
        # run_trial hands the environment a float32 action, which must be finite.
        with np.errstate(over="ignore"):
            forces = forces.astype(np.float32).astype(float)
        finite = np.isfinite(forces)
        if not finite.all() and not finite[running].all():
            bad = [trials[b] for b in running if not finite[b]]
            raise ValueError(f"action must be finite: {type(controller).__name__}.act_batch "
                             f"returned a non-finite force at t = {k * dt:.4f} s in trials {bad}")
        obs, state, u, done = physics.advance(k, forces, running)
        # Finished trials are not stepped: their rows stay as they ended. Each step's
        # observation is a fresh array: the controller may keep what it is given.
        if stopped:
            obs[stopped] = observation[stopped]
        observation = obs
        states.append(state)
        applied.append(u)
        done &= active
        if done.any():
            for b in np.flatnonzero(done).tolist():
                terminated[b], lengths[b] = True, k + 1
            active &= ~done
            running = np.flatnonzero(active).tolist()
            stopped = np.flatnonzero(~active).tolist()
            if not running:
                break

    states, applied = np.stack(states), np.stack(applied)
    window = window_steps(scenario)
    out = []
    for b, trial in enumerate(trials):
        m = lengths[b]
        forces_b = applied[:m, b].tolist()
        out.append(score_trial(states[:m, b], forces_b, terminated=terminated[b], steps=steps,
                               window=window, dt=dt,
                               track=float(envs[b].params.track_half_length),
                               rate_tolerance=float(scenario["rate_tolerance"])))
        if records is not None:
            records[trial] = [(j * dt + dt, states[j, b].copy(), u) for j, u in enumerate(forces_b)]
    return out
