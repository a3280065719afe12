"""Evaluation of a policy (or any controller) on the robustness benchmark's swing-up task.

Evaluation never uses the training reward: it is the robustness benchmark's
swing-up task and success criterion (:func:`dip_env.bench.run_trial`): both
links within 0.1 rad of upright with rates below 1 rad/s over the last 2 s of a
5.2 s episode, cart on the track.
"""

from __future__ import annotations

import os

from dip_env.bench import load_scenario, run_trials, summarise, validate_scenario

from .policy import PolicyController, load_policy_controller

__all__ = ["evaluate"]


def evaluate(controller=None, *, episodes: int = 100, seed: int = 0, scenario="nominal",
             n_jobs: int = 1, progress=None) -> dict:
    """Success rate and effort of a policy on the robustness benchmark's swing-up task.

    Parameters
    ----------
    controller : object, str, Path or None
        A controller with ``reset()`` and ``act(t, observation)`` (a
        :class:`controllers.rl.policy.PolicyController`, or any benchmark
        controller such as TVLQR for a side-by-side figure), or a policy
        directory for
        :func:`controllers.rl.policy.load_policy_controller` (None: the committed
        policy).
    episodes : int
        Seeded trials (trial i uses environment seed ``seed + i``).
    seed : int
        Run seed of :func:`dip_env.bench.run_trials`.
    scenario : str or dict
        Scenario name, file, or validated dictionary (default "nominal"). Its
        pendulum must be the policy's own (a policy runs only on the pendulum it
        was trained on; :func:`dip_env.bench.with_pendulum` replaces a
        scenario's pendulum).
    n_jobs : int
        joblib workers.
    progress : callable, optional
        Called with 1 after each trial.

    Returns
    -------
    dict
        ``scenario`` (its name), ``pendulum`` (the scenario's pendulum, by
        name), ``seed``, and the benchmark's summary
        (:func:`dip_env.bench.summarise`): ``trials`` (the number of
        episodes), ``successes``, ``success_rate``, ``ci_low``, ``ci_high`` (95 %
        Wilson), ``J_mean`` (mean of int 0.5 u^2 dt of the applied force,
        N^2 s), ``max_force_mean`` (N), ``swing_up_time_mean`` (s, over the
        successful episodes; None when none succeeded).

    Raises
    ------
    ValueError
        For ``episodes`` that is not a positive integer, an unknown scenario, a
        policy directory without its files, or a scenario whose pendulum is not
        the policy's (:meth:`controllers.rl.policy.PolicyController.check_scenario`).
    TypeError
        For a controller without ``reset()`` and ``act(t, observation)``.
    ImportError
        When a policy is to be loaded without the ``rl`` extra.
    """
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be a positive integer, got {episodes!r}")
    if controller is None or isinstance(controller, (str, os.PathLike)):
        controller = load_policy_controller(controller)
    elif not (callable(getattr(controller, "act", None))
              and callable(getattr(controller, "reset", None))):
        raise TypeError(f"controller must have reset() and act(t, observation), or be a policy "
                        f"path; got {type(controller).__name__}")
    sc = (validate_scenario(dict(scenario)) if isinstance(scenario, dict)
          else load_scenario(scenario))
    if isinstance(controller, PolicyController):
        controller.check_scenario(sc)
    results = run_trials(controller, sc, trials=episodes, seed=seed, n_jobs=n_jobs,
                         progress=progress)
    return {"scenario": sc["name"], "pendulum": sc["pendulum"]["name"], "seed": seed,
            **summarise(results)}
