"""One seeded trial: the episode, its timing, and the score that decides its success.

:func:`run_trial` runs one episode of a controller on a scenario through
``gym.make("DIPSwingUp-v0")``; the lockstep engine (:mod:`dip_env.bench.lockstep`)
runs many at once. Both hand what they recorded to :func:`score_trial`, the one
place where success is decided and a trial's figures are computed.

Success: over the last ``success_window`` seconds every link stays within
:data:`ANGLE_TOLERANCE` of upright with rates below the scenario's ``rate_tolerance``
(:data:`RATE_TOLERANCE` as written; carried to another pendulum in proportion to its
natural frequency), and the cart stays on the track, until the episode's last step.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import gymnasium as gym
import numpy as np

from dip_env.bench.scenario import (env_kwargs, episode_steps, trial_pulse, trial_scales,
                                    trial_scenario, window_steps)
from dip_env.model import upright_error
from dip_env.protocols import Controller, DeclaresBackgroundWork, RunsInRealTime

__all__ = ["ANGLE_TOLERANCE", "RATE_TOLERANCE", "TrialResult", "ActTiming", "score_trial",
           "run_trial"]

ANGLE_TOLERANCE = 0.1  # rad from upright
RATE_TOLERANCE = 1.0   # rad/s, a scenario's rate_tolerance unless it says otherwise


@dataclass(frozen=True)
class TrialResult:
    """Outcome of one seeded episode."""

    success: bool
    terminated: bool
    final_angle_error: float  # max over links, rad, at the end
    effort: float             # int 0.5 u^2 dt of the applied force (N^2 s)
    max_force: float          # N
    swing_up_time: float      # first time balance held until the end (s), nan if never
    residual_rms: float       # RMS over the success window of the largest link's upright
                              # error (rad), nan if the episode ended early
    # Background jobs (identifications, re-plans): how many ran, how many missed their lead,
    # and the wall time (s) of the longest; machine-dependent, so not part of equality.
    background_jobs: int = field(default=0, compare=False)
    background_late: int = field(default=0, compare=False)
    background_seconds_max: float = field(default=0.0, compare=False)


@dataclass(frozen=True)
class ActTiming:
    """Wall time of a controller's ``act()`` calls over one episode.

    Attributes
    ----------
    act_seconds : ndarray, shape (steps,)
        Wall time (s) of each call, less the background work it declared.
    background_seconds : tuple of float
        Wall time (s) of each declared background work (calls that had none are left out).
    background_lead : float or None
        The lead (s) the controller allows its background work; None if it declares none.
    """

    act_seconds: np.ndarray
    background_seconds: tuple
    background_lead: float | None


def score_trial(states, applied, *, terminated: bool, steps: int, window: int, dt: float,
                track: float, rate_tolerance: float = RATE_TOLERANCE) -> TrialResult:
    """Decide a trial's success and compute its figures from what its episode recorded.

    Parameters
    ----------
    states : ndarray, shape (m, 2(N+1))
        The true state after each of the m steps run (m <= ``steps``).
    applied : sequence of float, length m
        The force applied during each step (N).
    terminated : bool
        Whether the cart left the track (at step m).
    steps : int
        Steps of a full episode.
    window : int
        Steps of the success window.
    dt : float
        The control period (s).
    track : float
        Half-length of the trial's track (m).
    rate_tolerance : float
        The largest link rate (rad/s) of a held upright: the scenario's ``rate_tolerance``.

    Returns
    -------
    TrialResult
    """
    states = np.asarray(states, dtype=float)
    m, n = len(states), (states.shape[1] - 2) // 2
    held = np.zeros(steps, bool)
    worst = np.full(steps, np.nan)
    worst[:m] = upright_error(states[:, 1:1 + n]).max(axis=1)
    held[:m] = ((worst[:m] < ANGLE_TOLERANCE)
                & (np.abs(states[:, 2 + n:]).max(axis=1) < rate_tolerance)
                & (np.abs(states[:, 0]) <= track))
    # A running sum, not np.sum's pairwise one: the figures of record stay those of before.
    effort = max_force = 0.0
    for u in applied:
        effort += 0.5 * u ** 2 * dt
        max_force = max(max_force, abs(u))
    success = (not terminated) and m == steps and bool(held[-window:].all())
    if held[-1] and not terminated:
        last_fail = np.flatnonzero(~held)
        swing_up = (last_fail[-1] + 1 if last_fail.size else 0) * dt + dt
    else:
        swing_up = float("nan")
    # NaN where the episode ended early: the window was not reached.
    residual = float(np.sqrt(np.mean(worst[-window:] ** 2)))
    return TrialResult(success=bool(success), terminated=bool(terminated),
                       final_angle_error=float(worst[m - 1]), effort=float(effort),
                       max_force=float(max_force), swing_up_time=float(swing_up),
                       residual_rms=residual)


def run_trial(controller: Controller, scenario: dict, seed: int, trial: int, *, record=None,
              frames=None, fps: float = 50.0, timing: list | None = None,
              realtime: bool = False) -> TrialResult:
    """One seeded episode of a controller on a scenario.

    Parameters
    ----------
    controller : dip_env.protocols.Controller
        Has ``reset()`` and ``act(t, observation) -> force``.
    scenario : dict
        A validated scenario.
    seed, trial : int
        Run seed and trial index; the environment is reset with ``seed + trial`` and
        the trial's push (:func:`~dip_env.bench.scenario.trial_pulse`).
    record : list, optional
        When given, ``(t, true state, applied force)`` of every step is appended.
    frames : list, optional
        When given, rendered RGB frames (H, W, 3) are appended at about ``fps``.
    fps : float
        Frames per second of ``frames``.
    timing : list, optional
        When given, the :class:`ActTiming` of the episode is appended. The wall time
        of every ``act()`` call is measured; a controller that
        :class:`~dip_env.protocols.DeclaresBackgroundWork` has that work subtracted
        and timed on its own.
    realtime : bool
        Run the controller's background work on a thread in wall-clock time
        (:class:`~dip_env.protocols.RunsInRealTime`): while it runs, the loop is paced to
        the control period, and its result is used when it is ready. Default False: the
        work runs inside ``act()`` and its result is used at its lead, so the episode is
        the same on any computer. Either way, the result's ``background_jobs``,
        ``background_late`` and ``background_seconds_max`` say how many jobs ran, how many
        missed their lead and what the longest took.

    Returns
    -------
    TrialResult

    Raises
    ------
    ValueError
        With ``realtime`` for a controller that declares background work but cannot run
        it in real time.
    """
    background = isinstance(controller, DeclaresBackgroundWork)
    jobs = isinstance(controller, RunsInRealTime)
    if realtime and background and not jobs:
        raise ValueError(f"{type(controller).__name__} declares background work but cannot run "
                         f"it in real time (no set_realtime/background_jobs: "
                         f"dip_env.protocols.RunsInRealTime)")
    scenario = trial_scenario(scenario, seed, trial)
    dt = scenario["control_period"]
    steps = episode_steps(scenario)
    render = {"render_mode": "rgb_array"} if frames is not None else {}
    frame_every = max(1, int(round(1.0 / (fps * dt))))
    env = gym.make("DIPSwingUp-v0", max_episode_steps=steps, **render,
                   **env_kwargs(scenario, trial_scales(scenario, seed, trial)))
    states, forces = [], []
    realtime = bool(realtime and jobs)
    if jobs:
        controller.set_realtime(realtime)
    try:
        obs, info = env.reset(seed=seed + trial,
                              options={"push": trial_pulse(scenario, seed, trial)})
        controller.reset()
        track = env.unwrapped.params.track_half_length
        terminated = False
        act_seconds, background_seconds = np.zeros(steps), []
        paced_from = None  # (wall time, step) at which running background work started
        for k in range(steps):
            t = k * dt
            if paced_from is not None:
                # As on a rig: while the work runs, step k starts (k - k0) periods after it.
                wait = paced_from[0] + (k - paced_from[1]) * dt - time.perf_counter()
                if wait > 0:
                    time.sleep(wait)
            start = time.perf_counter()
            force = controller.act(t, obs)
            act_seconds[k] = time.perf_counter() - start
            if background and controller.background_seconds() > 0:
                background_seconds.append(controller.background_seconds())
                act_seconds[k] -= background_seconds[-1]
            if realtime:
                running = controller.background_running
                if running and paced_from is None:
                    paced_from = (time.perf_counter(), k)
                elif not running:
                    paced_from = None
            obs, _, terminated, truncated, info = env.step(np.array([force], np.float32))
            states.append(info["state"])
            forces.append(info["applied_force"])
            if record is not None:
                record.append((t + dt, info["state"].copy(), info["applied_force"]))
            if frames is not None and k % frame_every == 0:
                frames.append(env.render())
            if terminated or truncated:
                break
        if realtime:
            while controller.background_running:  # an episode that ended before its work did
                time.sleep(1e-3)
    finally:
        env.close()
        if jobs:
            controller.set_realtime(False)
    lead = float(controller.background_lead) if background else None
    if jobs:
        done = controller.background_jobs()
        background_seconds = [job.seconds for job in done]
        late = sum(bool(job.late(lead, realtime)) for job in done)
    else:
        late = sum(s > lead for s in background_seconds) if background else 0
    if timing is not None:
        timing.append(ActTiming(act_seconds=act_seconds[:len(states)],
                                background_seconds=tuple(background_seconds),
                                background_lead=lead))
    result = score_trial(states, forces, terminated=terminated, steps=steps,
                         window=window_steps(scenario), dt=dt, track=track,
                         rate_tolerance=float(scenario["rate_tolerance"]))
    if not background:
        return result
    return replace(result, background_jobs=len(background_seconds), background_late=int(late),
                   background_seconds_max=float(max(background_seconds, default=0.0)))
