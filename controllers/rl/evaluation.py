"""Evaluation of a policy (or any controller) on the robustness benchmark's swing-up task.

Evaluation never uses the training reward: it is the robustness benchmark's
swing-up task and success criterion (:func:`dip_env.robustness.run_trial`): both
links within 0.1 rad of upright with rates below 1 rad/s over the last 2 s of a
5.2 s episode, cart on the track.
"""

from __future__ import annotations

import os

import numpy as np

from .policy import load_policy_controller

__all__ = ["evaluate"]


def _summary(results) -> dict:
    from dip_env.robustness import wilson_interval

    n = len(results)
    k = sum(r.success for r in results)
    low, high = wilson_interval(k, n)
    times = [r.swing_up_time for r in results if r.success]
    return {
        "episodes": n,
        "successes": k,
        "success_rate": k / n if n else float("nan"),
        "ci_low": low,
        "ci_high": high,
        "J_mean": float(np.mean([r.effort for r in results])) if n else float("nan"),
        "max_force_mean": float(np.mean([r.max_force for r in results])) if n else float("nan"),
        # over the successful episodes: a failed one has no swing-up time
        "swing_up_time_mean": float(np.mean(times)) if times else float("nan"),
    }


def evaluate(controller=None, *, episodes: int = 100, seed: int = 0, scenario="nominal",
             n_jobs: int = 1, progress=None) -> dict:
    """Success rate and effort of a policy on the robustness benchmark's swing-up task.

    Parameters
    ----------
    controller : object, str, Path or None
        A controller with ``reset()`` and ``act(t, observation)`` (a
        :class:`PolicyController`, or any benchmark controller such as TVLQR for a
        side-by-side figure), or a policy directory for
        :func:`load_policy_controller` (None: the committed policy).
    episodes : int
        Seeded trials (trial i uses environment seed ``seed + i``).
    seed : int
        Run seed of :func:`dip_env.robustness.run_trials`.
    scenario : str or dict
        Scenario name, file, or validated dictionary (default "nominal").
    n_jobs : int
        joblib workers.
    progress : callable, optional
        Called with 1 after each trial.

    Returns
    -------
    dict
        ``episodes``, ``successes``, ``success_rate``, ``ci_low``, ``ci_high``
        (95 % Wilson), ``J_mean`` (mean of int 0.5 u^2 dt of the applied force,
        N^2 s), ``max_force_mean`` (N), ``swing_up_time_mean`` (s, over the
        successful episodes; NaN when none), and ``scenario``, ``seed``.
    """
    from dip_env.robustness import load_scenario, run_trials, validate_scenario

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
    results = run_trials(controller, sc, trials=episodes, seed=seed, n_jobs=n_jobs,
                         progress=progress)
    return {"scenario": sc["name"], "seed": seed, **_summary(results)}
