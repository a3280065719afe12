"""Closed-loop rollouts in lockstep: B seeded trials stepped together, one controller call per period.

:func:`dip_env.robustness.run_trial` runs one episode through ``gym.make``; per
control step it pays for the wrappers, the ``info`` dictionary, a handful of
small NumPy calls in the environment and as many again in the controller. With a
physics step of a few tens of microseconds, that overhead is most of a rollout.

:func:`run_batch` runs B trials of one scenario at once. Each trial keeps its own
``DIPSwingUpEnv`` (its perturbed model, its ``MjData`` and its seeded
``np_random``), reset exactly as in :func:`~dip_env.robustness.run_trial`; the
environment's step (clipping, delay, force noise, pulses, measurement noise,
quantisation, observation) is then done here for all B trials with array
operations, MuJoCo is stepped trial by trial on the persistent ``MjData`` (so
the constraint solver's warm start carries over as in the environment), and a
:class:`~dip_env.protocols.BatchController` computes the B forces in one call.

The random draws are those of the environment: after ``reset(seed=seed + trial)``
each trial's generator yields, per step, the force noise (if any) and then the
measurement noise (if any), so the whole episode's normals are drawn in one call
in that order. The termination and success bookkeeping is that of ``run_trial``.
The result, trial for trial, equals ``run_trial``'s to the last bit;
``tests/test_batch.py`` checks every field and the recorded states on scenarios
with every realism setting on. A change to ``DIPSwingUpEnv.step`` must be
mirrored in :meth:`_Lockstep.step`.
"""

from __future__ import annotations

import math
import numbers
from typing import Callable, Sequence

import mujoco
import numpy as np

from dip_env.env import DIPSwingUpEnv
from dip_env.model import upright_error
from dip_env.protocols import BatchController

__all__ = ["DEFAULT_BATCH_SIZE", "run_batch", "run_chunk", "run_many", "supports_batch",
           "batchable_scenario"]

#: Trials stepped together by :func:`run_chunk`. Past a few dozen the per-step
#: cost of the array operations is spread thin; more only delays the progress bar.
DEFAULT_BATCH_SIZE = 32


def batchable_scenario(scenario: dict) -> bool:
    """Whether a scenario's trials can be stepped in lockstep.

    The lockstep path shares one set of realism settings among its trials and
    measures rates with a sensor; a family (settings drawn per trial) or rates
    differenced from the encoders (or none) run trial by trial instead, with the
    same results.
    """
    from dip_env.robustness import has_ranges

    return not has_ranges(scenario) and scenario["rate_measurement"] == "sensor"


def supports_batch(controller) -> bool:
    """Whether a controller can be stepped in lockstep.

    It must have ``reset_batch`` and ``act_batch``
    (:class:`~dip_env.protocols.BatchController`); one that has them but cannot
    batch in some configuration says so with a false ``batchable`` attribute.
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


class _Lockstep:
    """B environments of one scenario, reset for their trials and stepped together."""

    def __init__(self, scenario: dict, seed: int, trials: list[int]):
        from dip_env.robustness import env_kwargs, trial_pulse, trial_scales

        dt = scenario["control_period"]
        self.dt = dt
        self.steps = int(round((scenario["tf"] + scenario["hold_seconds"]) / dt))
        self.n_trials = len(trials)
        envs, first_obs, first_state = [], [], []
        # Trials with the same parameters (every trial when there is no spread) share one
        # compiled model: the compile is a sizeable part of a rollout.
        compiled: dict[str, DIPSwingUpEnv] = {}
        self.datas = []
        settings = [env_kwargs(scenario, trial_scales(scenario, seed, i)) for i in trials]
        keys = [repr(sorted(kwargs.items())) for kwargs in settings]
        for i, kwargs, key in zip(trials, settings, keys):
            env = compiled.get(key)
            if env is None:
                env = compiled[key] = DIPSwingUpEnv(**kwargs)
            obs, _ = env.reset(seed=seed + i)
            data = env.data
            if keys.count(key) > 1:  # the next reset of this env must not move this trial
                data = mujoco.MjData(env.model)
                mujoco.mj_copyData(data, env.model, env.data)
            # reset() made a fresh generator; this trial keeps it after the next reset.
            envs.append((env, env.np_random))
            self.datas.append(data)
            first_obs.append(obs)
            first_state.append(env.state())
        env0 = envs[0][0]
        self.n_links = n = env0.n_links
        self.nq = nq = n + 1
        self.models = [env.model for env, _ in envs]
        self.n_substeps = env0.n_substeps
        # The realism settings are the scenario's, the same for every trial; the limits
        # come from each trial's parameters.
        self.limit = np.array([float(env.params.force_limit) for env, _ in envs])
        self.track = np.array([float(env.params.track_half_length) for env, _ in envs])
        self.delay = env0.action_delay
        self.action_noise = env0.action_noise
        self.obs_noise = env0.obs_noise
        self.noisy = bool(np.any(self.obs_noise > 0.0))
        self.quantized = np.flatnonzero(env0.obs_quantization > 0.0)
        self.quantum = env0.obs_quantization[self.quantized]
        per_step = (1 if self.action_noise else 0) + (2 * nq if self.noisy else 0)
        # The whole episode's normals at once: a generator yields the same stream in one
        # call as in the environment's per-step calls.
        self.normals = np.stack([rng.standard_normal(self.steps * per_step).reshape(self.steps, per_step)
                                 for _, rng in envs]) if per_step else None
        pulses = np.array([trial_pulse(scenario, seed, i) for i in trials])
        self.pulse_force, self.pulse_start, self.pulse_end = pulses.T
        self.buffer = np.zeros((self.delay, self.n_trials))
        self.buffer_index = 0
        self.observation = np.array(first_obs)
        self.state = np.array(first_state)
        self._qpos = [d.qpos for d in self.datas]
        self._qvel = [d.qvel for d in self.datas]
        self._ctrl = [d.ctrl for d in self.datas]
        self._qfrc = [d.qfrc_applied for d in self.datas]

    def step(self, k: int, forces: np.ndarray, active: np.ndarray):
        """Apply the commanded forces (N, float32-rounded, finite) of step k to the active trials,
        as ``env.step`` does.

        Returns the applied forces (B,) and the termination flags (B,); the state and
        observation of the active trials are updated in place.
        """
        limit = self.limit
        commanded = np.clip(forces, -limit, limit)
        applied = commanded
        if self.delay:
            applied = self.buffer[self.buffer_index].copy()
            self.buffer[self.buffer_index] = commanded
            self.buffer_index = (self.buffer_index + 1) % self.delay
        if self.action_noise:
            applied = np.clip(applied + self.action_noise * self.normals[:, k, 0], -limit, limit)
        t = k * self.dt
        pulse = np.where((self.pulse_force != 0.0) & (self.pulse_start <= t) & (t < self.pulse_end),
                         self.pulse_force, 0.0).tolist()
        applied_list = applied.tolist()
        models, datas, nsub, ctrl, qfrc = self.models, self.datas, self.n_substeps, self._ctrl, self._qfrc
        mj_step = mujoco.mj_step
        for b in np.flatnonzero(active).tolist():
            ctrl[b][0] = applied_list[b]
            qfrc[b][0] = pulse[b]
            mj_step(models[b], datas[b], nstep=nsub)
        # Finished trials are not stepped: their rows stay as they ended and are masked below.
        qpos = np.array(self._qpos)
        qvel = np.array(self._qvel)
        rows = active
        nq = self.nq
        state = self.state
        state[rows, 0] = qpos[rows, 0]
        state[rows, 1:nq] = np.cumsum(qpos[rows, 1:], axis=1)
        state[rows, nq] = qvel[rows, 0]
        state[rows, nq + 1:] = np.cumsum(qvel[rows, 1:], axis=1)
        if self.noisy:
            measured = state[rows] + self.obs_noise * self.normals[rows, k, -2 * nq:]
        else:
            measured = state[rows]
        if self.quantized.size:
            q = self.quantum
            measured[:, self.quantized] = np.round(measured[:, self.quantized] / q) * q
        # math.sin, not np.sin: the environment's observation is made with the math module,
        # and NumPy's vectorised sine may differ from it in the last bit.
        angles = measured[:, 1:nq].tolist()
        obs = self.observation
        obs[rows, 0] = measured[:, 0]
        obs[rows, 1:nq] = [[math.sin(a) for a in row] for row in angles]
        obs[rows, nq:2 * nq - 1] = [[math.cos(a) for a in row] for row in angles]
        obs[rows, 2 * nq - 1:] = measured[:, nq:]
        terminated = np.abs(qpos[:, 0]) > self.track
        return applied, terminated & active


def run_batch(controller, scenario: dict, seed: int, trials: Sequence[int], *,
              records: dict | None = None) -> list:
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
    from dip_env.robustness import ANGLE_TOLERANCE, RATE_TOLERANCE, TrialResult

    if not supports_batch(controller):
        raise ValueError(f"{type(controller).__name__} has no reset_batch/act_batch; "
                         f"run it with dip_env.robustness.run_trial")
    if not batchable_scenario(scenario):
        raise ValueError(f"scenario {scenario['name']!r} draws its settings per trial or has no "
                         "rate sensor; run it with dip_env.robustness.run_trial")
    trials = _trial_indices(trials)
    sim = _Lockstep(scenario, seed, trials)
    B, steps, dt, n = sim.n_trials, sim.steps, sim.dt, sim.n_links
    window = int(round(scenario["success_window"] / dt))
    applied_history = np.zeros((B, steps))
    held = np.zeros((B, steps), bool)
    worst = np.full((B, steps), np.nan)
    final_error = np.zeros(B)
    last_step = np.full(B, steps - 1)
    terminated = np.zeros(B, bool)
    active = np.ones(B, bool)
    states = np.zeros((B, steps, 2 * sim.nq)) if records is not None else None
    controller.reset_batch(B)
    for k in range(steps):
        # A copy: the controller may keep what it is given.
        forces = np.asarray(controller.act_batch(k * dt, sim.observation.copy()), dtype=float)
        if forces.shape != (B,):
            raise ValueError(f"{type(controller).__name__}.act_batch returned shape {forces.shape} "
                             f"for {B} trials; expected ({B},)")
        # run_trial hands the environment a float32 action, which must be finite.
        with np.errstate(over="ignore"):
            forces = forces.astype(np.float32).astype(float)
        if not np.all(np.isfinite(forces[active])):
            bad = [trials[b] for b in np.flatnonzero(active & ~np.isfinite(forces))]
            raise ValueError(f"action must be finite: {type(controller).__name__}.act_batch "
                             f"returned a non-finite force at t = {k * dt:.4f} s in trials {bad}")
        applied, ended = sim.step(k, forces, active)
        x = sim.state
        applied_history[active, k] = applied[active]
        err = upright_error(x[:, 1:1 + n]).max(axis=1)
        ok = ((err < ANGLE_TOLERANCE) & (np.abs(x[:, 2 + n:]).max(axis=1) < RATE_TOLERANCE)
              & (np.abs(x[:, 0]) <= sim.track))
        held[active, k] = ok[active]
        worst[active, k] = err[active]
        final_error[active] = err[active]
        if states is not None:
            states[active, k] = x[active]
        if ended.any():
            terminated |= ended
            last_step[ended] = k
            active &= ~ended
            if not active.any():
                break

    out = []
    for b, trial in enumerate(trials):
        k = int(last_step[b])
        forces_b = applied_history[b, :k + 1].tolist()
        # The same running sum as run_trial, so that the effort agrees to the last bit.
        effort = max_force = 0.0
        for u in forces_b:
            effort += 0.5 * u ** 2 * dt
            max_force = max(max_force, abs(u))
        held_b = held[b]
        success = (not terminated[b]) and k == steps - 1 and bool(held_b[-window:].all())
        if held_b[-1] and not terminated[b]:
            last_fail = np.flatnonzero(~held_b)
            swing_up = (last_fail[-1] + 1 if last_fail.size else 0) * dt + dt
        else:
            swing_up = float("nan")
        out.append(TrialResult(success=bool(success), terminated=bool(terminated[b]),
                               final_angle_error=float(final_error[b]), effort=float(effort),
                               max_force=float(max_force), swing_up_time=float(swing_up),
                               residual_rms=float(np.sqrt(np.mean(worst[b, -window:] ** 2)))))
        if records is not None:
            records[trial] = [(j * dt + dt, states[b, j].copy(), forces_b[j])
                              for j in range(k + 1)]
    return out


def run_chunk(controller, scenario: dict, seed: int, trials: Sequence[int], *,
              batch_size: int = DEFAULT_BATCH_SIZE,
              progress: Callable[[int], object] | None = None) -> list:
    """Trials of one controller, in lockstep batches when it batches, else one by one.

    Parameters
    ----------
    controller : object
        A :class:`~dip_env.protocols.Controller`; a
        :class:`~dip_env.protocols.BatchController` is run by :func:`run_batch`.
    scenario : dict
        A validated scenario.
    seed : int
        Run seed.
    trials : sequence of int
        Trial indices.
    batch_size : int
        Trials per lockstep batch.
    progress : callable, optional
        Called with the number of trials finished, after each trial or batch.

    Returns
    -------
    list of TrialResult
        In the order of ``trials``; identical whichever path ran them.
    """
    from dip_env.robustness import run_trial

    if isinstance(batch_size, bool) or not isinstance(batch_size, numbers.Integral) or batch_size < 1:
        raise ValueError(f"batch_size must be a positive integer, got {batch_size!r}")
    trials = list(trials)
    out = []
    if not (supports_batch(controller) and batchable_scenario(scenario)):
        for i in trials:
            out.append(run_trial(controller, scenario, seed, i))
            if progress:
                progress(1)
        return out
    for start in range(0, len(trials), batch_size):
        part = run_batch(controller, scenario, seed, trials[start:start + batch_size])
        out.extend(part)
        if progress:
            progress(len(part))
    return out


def run_many(jobs: Sequence[tuple[object, dict]], *, trials: int, seed: int = 0, n_jobs: int = 1,
             progress: Callable[[int], object] | None = None) -> list[list]:
    """The trials of several (controller, scenario) pairs, on joblib's loky workers when ``n_jobs != 1``.

    Unlike one :func:`dip_env.robustness.run_trials` call per pair, every pair's
    chunks go to one pool at once: with the few trials per level of a criteria
    sweep, the workers do not wait for each other at the end of every pair.

    Parameters
    ----------
    jobs : sequence of (controller, scenario)
        Each controller with a validated scenario.
    trials : int
        Trials per pair, 0 .. trials-1, seeded as in ``run_trials``.
    seed : int
        Run seed.
    n_jobs : int
        Worker processes; 1 runs here, -1 on every CPU.
    progress : callable, optional
        Called with the number of trials finished, chunk by chunk.

    Returns
    -------
    list of list of TrialResult
        One list per pair, in trial order; identical to ``run_trials`` for each.
    """
    if isinstance(trials, bool) or not isinstance(trials, numbers.Integral) or trials < 1:
        raise ValueError(f"trials must be a positive integer, got {trials!r}")
    if isinstance(n_jobs, bool) or not isinstance(n_jobs, numbers.Integral) or n_jobs == 0:
        raise ValueError(f"n_jobs must be a non-zero integer (-1 for every CPU), got {n_jobs!r}")
    jobs = list(jobs)
    if n_jobs == 1:
        return [run_chunk(controller, scenario, seed, range(trials), progress=progress)
                for controller, scenario in jobs]
    from joblib import Parallel, cpu_count, delayed

    workers = cpu_count() if n_jobs < 0 else n_jobs
    tasks = []  # (pair index, trial indices)
    for j, (controller, scenario) in enumerate(jobs):
        # A lockstep batch is fast when large; one-by-one trials balance better in small chunks.
        lockstep = supports_batch(controller) and batchable_scenario(scenario)
        size = DEFAULT_BATCH_SIZE if lockstep else max(1, -(-trials // (4 * workers)))
        tasks += [(j, c.tolist()) for c in np.array_split(np.arange(trials), -(-trials // size))]
    out = [[] for _ in jobs]
    parallel = Parallel(n_jobs=n_jobs, backend="loky", return_as="generator")
    for (j, _), part in zip(tasks, parallel(delayed(run_chunk)(jobs[j][0], jobs[j][1], seed, chunk)
                                            for j, chunk in tasks)):
        out[j].extend(part)
        if progress:
            progress(len(part))
    return out
