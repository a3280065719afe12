"""The environment the RL baseline trains on: ``DIPSwingUp-v0`` with an RL-friendly reward and starts.

Training uses the same environment as everyone else with two RL-friendly
settings, both documented in the per-algorithm YAML files of
``controllers/rl/hyperparams``:

* a coarser control period (0.02 s instead of the benchmark's 0.005 s): the
  policy controller (:class:`controllers.rl.policy.PolicyController`) holds each
  action over the corresponding number of benchmark steps, which reproduces the
  training dynamics exactly;
* a reward variant (:class:`SwingUpTrainingWrapper`): the environment's reward
  plus a balance bonus that is only earned near upright at low rates. A plain
  tip-height reward learns to swing up quickly but settles into spinning through
  the top with brief catches, a well-known local optimum; part of the episodes
  also start near upright so that balancing is learnt early.

The wrapper is plain Gymnasium; only :func:`make_training_env` needs
Stable-Baselines3 (for its ``Monitor``), imported when called.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np

import dip_env  # noqa: F401  (registers DIPSwingUp-v0 for gym.make)
from dip_env.model import upright_error
from dip_env.rewards import tolerance

from .config import complete_env_settings, require_rl

__all__ = ["REWARDS", "SwingUpTrainingWrapper", "make_training_env"]

#: Reward variants of :class:`SwingUpTrainingWrapper`.
REWARDS = ("env", "balance")


class SwingUpTrainingWrapper(gym.Wrapper):
    """RL-friendly reward and start states on top of ``DIPSwingUp-v0`` (training only).

    Parameters
    ----------
    env : gymnasium.Env
        A ``DIPSwingUp-v0`` environment (with its TimeLimit).
    reward : {"env", "balance"}
        ``"env"`` keeps the environment's reward; ``"balance"`` adds
        ``balance_weight * tol(max_i |th_i - pi|, balance_angle_margin) *
        tol(max_i |th_i'|, balance_rate_margin)``, a bonus in [0, 1] only earned
        near upright with small rates (``tol`` is the gaussian
        :func:`dip_env.rewards.tolerance`, 1 at 0 and 0.1 at the margin).
        The bonus is in ``info["reward_terms"]["balance"]``.
    balance_weight : float
        Weight of the bonus (the environment's reward is in [0, 1]).
    balance_angle_margin : float
        rad.
    balance_rate_margin : float
        rad/s.
    upright_start_prob : float
        Probability in [0, 1] that an episode starts near upright instead of
        hanging: angles pi + U(-0.3, 0.3) rad, rates U(-1, 1) rad/s, cart at
        U(-0.3, 0.3) m, at rest. Drawn from the environment's seeded generator.
    """

    def __init__(self, env, *, reward="balance", balance_weight=1.0, balance_angle_margin=0.3,
                 balance_rate_margin=2.0, upright_start_prob=0.0):
        super().__init__(env)
        if reward not in REWARDS:
            raise ValueError(f"reward must be one of {REWARDS}, got {reward!r}")
        for name, value in (("balance_weight", balance_weight),
                            ("balance_angle_margin", balance_angle_margin),
                            ("balance_rate_margin", balance_rate_margin)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a non-negative number, got {value!r}")
        if balance_angle_margin == 0 or balance_rate_margin == 0:
            raise ValueError("balance margins must be positive")
        if not (isinstance(upright_start_prob, (int, float)) and 0.0 <= upright_start_prob <= 1.0):
            raise ValueError(f"upright_start_prob must be in [0, 1], got {upright_start_prob!r}")
        self.reward_kind = reward
        self.balance_weight = float(balance_weight)
        self.balance_angle_margin = float(balance_angle_margin)
        self.balance_rate_margin = float(balance_rate_margin)
        self.upright_start_prob = float(upright_start_prob)
        self._n_links = env.unwrapped.n_links

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        rng = self.env.unwrapped.np_random
        if not options and self.upright_start_prob > 0 and rng.uniform() < self.upright_start_prob:
            n = self._n_links
            start = np.concatenate([
                rng.uniform(-0.3, 0.3, 1),
                np.pi + rng.uniform(-0.3, 0.3, n),
                np.zeros(1),
                rng.uniform(-1.0, 1.0, n)])
            obs, info = self.env.reset(options={"state": start})
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self.reward_kind == "balance":
            n = self._n_links
            state = info["state"]
            err = upright_error(state[1:1 + n]).max()
            rate = np.abs(state[2 + n:]).max()
            bonus = (tolerance(float(err), margin=self.balance_angle_margin)
                     * tolerance(float(rate), margin=self.balance_rate_margin))
            info["reward_terms"] = {**info["reward_terms"], "balance": bonus}
            reward = float(reward) + self.balance_weight * bonus
        return obs, reward, terminated, truncated, info


def make_training_env(env_settings: dict | None = None, *, seed: int | None = None,
                      monitor_file: str | None = None):
    """One training environment: ``DIPSwingUp-v0``, the wrapper, actions in [-1, 1], Monitor.

    Parameters
    ----------
    env_settings : dict, optional
        Keys of :data:`controllers.rl.config.ENV_DEFAULTS` (missing ones take
        their default).
    seed : int, optional
        Seeds the environment's generator and the action space.
    monitor_file : str, optional
        Prefix of the Monitor CSV (``<monitor_file>.monitor.csv``); None keeps no log.

    Returns
    -------
    stable_baselines3.common.monitor.Monitor
        The wrapped environment; observations of shape (3N+2,), actions of shape (1,).

    Raises
    ------
    ImportError
        Without the ``rl`` extra.
    ValueError
        For an unknown setting or an episode shorter than one control period.
    """
    require_rl()
    from stable_baselines3.common.monitor import Monitor

    settings = complete_env_settings(env_settings)
    dt = float(settings["control_period"])
    steps = int(round(settings["episode_seconds"] / dt))
    if steps < 1:
        raise ValueError(f"episode_seconds {settings['episode_seconds']} is shorter than one "
                         f"control period {dt}")
    env = gym.make("DIPSwingUp-v0", control_period=dt, max_episode_steps=steps,
                   reset_noise_scale=settings["reset_noise_scale"])
    env = SwingUpTrainingWrapper(
        env, reward=settings["reward"], balance_weight=settings["balance_weight"],
        balance_angle_margin=settings["balance_angle_margin"],
        balance_rate_margin=settings["balance_rate_margin"],
        upright_start_prob=settings["upright_start_prob"])
    env = gym.wrappers.RescaleAction(env, min_action=np.float32(-1.0), max_action=np.float32(1.0))
    env = Monitor(env, monitor_file)
    if seed is not None:
        env.reset(seed=seed)
        env.action_space.seed(seed)
    return env
