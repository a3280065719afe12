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

With a robustness scenario in the settings (``env.scenario``, e.g. ``lab``),
training does domain randomisation instead (:class:`RigFamilyTrainingEnv`):
every episode is a new rig drawn exactly as the benchmark draws a trial, run
with the benchmark's physics (its 5 ms step, delays, lag, noise and push), the
policy's action repeated over the benchmark steps of one decision period, as
:class:`controllers.rl.policy.PolicyController` holds it there.

The wrappers are plain Gymnasium; only :func:`make_training_env` needs
Stable-Baselines3 (for its ``Monitor``), imported when called.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np

import dip_env  # noqa: F401  (registers DIPSwingUp-v0 for gym.make)
from dip_env.env import DIPSwingUpEnv
from dip_env.model import upright_error
from dip_env.rewards import tolerance
from dip_env.bench import (env_kwargs, trial_pulse, trial_scales, trial_scenario,
                           validate_scenario)

from .config import complete_env_settings, require_rl
from .observation import OBSERVATIONS, EncoderObserver, observation_dim

__all__ = ["REWARDS", "TRAINING_SEED_BASE", "SwingUpTrainingWrapper", "RigFamilyTrainingEnv",
           "balance_bonus", "training_run_seed", "make_training_env"]

#: Run seeds of domain-randomised training are ``TRAINING_SEED_BASE + seed`` (the training
#: seed, plus the copy's index). The benchmark evaluates with run seed 0 (trials 0-499)
#: and selects and tunes with run seed 1000: a trial's rig is drawn from
#: ``default_rng([run seed, trial, ...])`` and its noise from the env seed ``run seed +
#: trial``, so training run seeds from 10^6 on meet none of their rigs nor their noise
#: (for training seeds and episode counts below 10^6 - 2000).
TRAINING_SEED_BASE = 1_000_000


def training_run_seed(seed: int) -> int:
    """The benchmark run seed whose trials are the episodes of a training env seeded ``seed``.

    Parameters
    ----------
    seed : int
        A training env's seed, in [0, 10^6).

    Returns
    -------
    int
        ``TRAINING_SEED_BASE + seed``.

    Raises
    ------
    ValueError
        For a seed outside [0, 10^6), whose stream could meet the evaluation seeds.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) \
            or not 0 <= seed < TRAINING_SEED_BASE:
        raise ValueError(f"a training seed must be an integer in [0, {TRAINING_SEED_BASE}), "
                         f"got {seed!r}")
    return TRAINING_SEED_BASE + int(seed)


def balance_bonus(state, n_links: int, angle_margin: float, rate_margin: float) -> float:
    """The balance bonus of a true state, in [0, 1] (see :class:`SwingUpTrainingWrapper`).

    Parameters
    ----------
    state : ndarray, shape (2(N+1),)
        [x, th_1..N, x', th_1'..th_N'] (m, rad, m/s, rad/s).
    n_links : int
        N.
    angle_margin : float
        rad from upright where the bonus falls to 0.1.
    rate_margin : float
        rad/s where it falls to 0.1.
    """
    n = n_links
    err = upright_error(state[1:1 + n]).max()
    rate = np.abs(state[2 + n:]).max()
    return (tolerance(float(err), margin=angle_margin)
            * tolerance(float(rate), margin=rate_margin))

#: Reward variants of :class:`SwingUpTrainingWrapper`.
REWARDS = ("env", "balance")


def _check_reward_settings(reward, balance_weight, balance_angle_margin, balance_rate_margin,
                           upright_start_prob, catch_start):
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
    catch_prob, catch_angle, catch_rate = catch_start
    if not (isinstance(catch_prob, (int, float)) and 0.0 <= catch_prob <= 1.0):
        raise ValueError(f"catch_start_prob must be in [0, 1], got {catch_prob!r}")
    if upright_start_prob + catch_prob > 1.0:
        raise ValueError(f"upright_start_prob + catch_start_prob must be at most 1, got "
                         f"{upright_start_prob} + {catch_prob}")
    for name, value in (("catch_start_angle", catch_angle), ("catch_start_rate", catch_rate)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive number, got {value!r}")


def _upright_start(rng, n_links: int, angle: float = 0.3, rate: float = 1.0) -> np.ndarray:
    """Near upright: angles pi + U(-angle, angle) rad, rates U(-rate, rate) rad/s, cart
    U(-0.3, 0.3) m at rest."""
    n = n_links
    return np.concatenate([rng.uniform(-0.3, 0.3, 1), np.pi + rng.uniform(-angle, angle, n),
                           np.zeros(1), rng.uniform(-rate, rate, n)])


def _start_state(rng, n_links: int, upright_prob: float, catch_start: tuple):
    """A drawn start state, or None to start hanging (one uniform draw picks the kind).

    With ``catch_start[0]`` 0 this draws exactly what the upright starts alone drew.
    """
    catch_prob, catch_angle, catch_rate = catch_start
    draw = rng.uniform()
    if draw < upright_prob:
        return _upright_start(rng, n_links)
    if draw < upright_prob + catch_prob:
        return _upright_start(rng, n_links, catch_angle, catch_rate)
    return None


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
    catch_start_prob : float
        Probability in [0, 1 - upright_start_prob] that an episode starts in
        the catch instead: angles pi + U(-catch_start_angle, catch_start_angle)
        rad, rates U(-catch_start_rate, catch_start_rate) rad/s, the cart as an
        upright start: states a swing-up must catch, which a policy meets
        rarely while it learns to swing.
    catch_start_angle : float
        rad (1 rad: the DIP's optimal swing-up is 1 rad from upright 0.4 s
        before its end).
    catch_start_rate : float
        rad/s (5 rad/s: about its largest rate there).
    """

    def __init__(self, env, *, reward="balance", balance_weight=1.0, balance_angle_margin=0.3,
                 balance_rate_margin=2.0, upright_start_prob=0.0, catch_start_prob=0.0,
                 catch_start_angle=1.0, catch_start_rate=5.0):
        super().__init__(env)
        self.catch_start = (catch_start_prob, catch_start_angle, catch_start_rate)
        _check_reward_settings(reward, balance_weight, balance_angle_margin,
                               balance_rate_margin, upright_start_prob, self.catch_start)
        self.reward_kind = reward
        self.balance_weight = float(balance_weight)
        self.balance_angle_margin = float(balance_angle_margin)
        self.balance_rate_margin = float(balance_rate_margin)
        self.upright_start_prob = float(upright_start_prob)
        self._n_links = env.unwrapped.n_links

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        rng = self.env.unwrapped.np_random
        if not options and (self.upright_start_prob > 0 or self.catch_start[0] > 0):
            start = _start_state(rng, self._n_links, self.upright_start_prob, self.catch_start)
            if start is not None:
                obs, info = self.env.reset(options={"state": start})
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self.reward_kind == "balance":
            bonus = balance_bonus(info["state"], self._n_links, self.balance_angle_margin,
                                  self.balance_rate_margin)
            info["reward_terms"] = {**info["reward_terms"], "balance": bonus}
            reward = float(reward) + self.balance_weight * bonus
        return obs, reward, terminated, truncated, info


class RigFamilyTrainingEnv(gym.Env):
    """Domain randomisation over a robustness scenario: each episode is one benchmark trial.

    Episode k of a run seed s is the benchmark's trial k of run seed s
    (:func:`dip_env.bench.run_trial`): the same rig (the family's ranges drawn
    by :func:`dip_env.bench.trial_scenario`, the parameter errors by
    ``trial_scales``, the push by ``trial_pulse``), the same environment settings
    (``env_kwargs``), the environment reset with seed ``s + k`` so that its start
    noise, measurement and force noise are the trial's own, and the push given to
    the environment as the benchmark gives it (the ``push`` reset option). One
    :meth:`step` repeats the policy's action over the ``decision_period / scenario
    control period`` benchmark steps, as :class:`controllers.rl.policy.PolicyController`
    holds it,
    so an episode started hanging is the benchmark trial under the same actions
    (``tests/test_rl_lab.py`` checks it step for step). Episodes are longer than
    the benchmark's (``episode_seconds``); the reward is the environment's plus
    the balance bonus (:class:`SwingUpTrainingWrapper`), averaged over the
    repeated steps.

    Parameters
    ----------
    scenario : dict
        A validated scenario (:func:`dip_env.bench.load_scenario`), usually a
        family such as ``lab``.
    run_seed : int
        The benchmark run seed whose trials the episodes are; :meth:`reset` with a
        seed replaces it by :func:`training_run_seed` of that seed, so that
        seeding the env never puts it on the evaluation seeds.
    decision_period : float
        The policy's decision period (s), a whole multiple of the scenario's
        control period.
    episode_seconds : float
        Length of an episode (s); it is truncated after that many decision periods.
    observation : {"env", "encoders"}
        What the policy sees (:mod:`controllers.rl.observation`).
    reward, balance_weight, balance_angle_margin, balance_rate_margin
        As :class:`SwingUpTrainingWrapper`.
    upright_start_prob : float
        Probability in [0, 1] that an episode starts near upright (angles pi +
        U(-0.3, 0.3) rad, rates U(-1, 1) rad/s, cart U(-0.3, 0.3) m) on the
        trial's rig; drawn from ``default_rng([run seed, k, 4])``, a stream the
        benchmark does not use, so hanging episodes keep the trial's noise.
    catch_start_prob, catch_start_angle, catch_start_rate
        As :class:`SwingUpTrainingWrapper`, from the same draw.

    Attributes
    ----------
    force_limit : float
        Force of the action +1 (N), the nominal pendulum's limit.
    episode : int
        The trial index of the current episode (-1 before the first reset).
    """

    metadata = {"render_modes": []}

    def __init__(self, scenario: dict, *, run_seed: int, decision_period: float = 0.02,
                 episode_seconds: float = 8.0, observation: str = "encoders",
                 reward: str = "balance", balance_weight: float = 1.0,
                 balance_angle_margin: float = 0.3, balance_rate_margin: float = 2.0,
                 upright_start_prob: float = 0.0, catch_start_prob: float = 0.0,
                 catch_start_angle: float = 1.0, catch_start_rate: float = 5.0):
        super().__init__()
        self.scenario = validate_scenario(dict(scenario))
        self.catch_start = (catch_start_prob, catch_start_angle, catch_start_rate)
        _check_reward_settings(reward, balance_weight, balance_angle_margin,
                               balance_rate_margin, upright_start_prob, self.catch_start)
        if observation not in OBSERVATIONS:
            raise ValueError(f"observation must be one of {OBSERVATIONS}, got {observation!r}")
        if isinstance(run_seed, bool) or not isinstance(run_seed, (int, np.integer)) \
                or run_seed < 0:
            raise ValueError(f"run_seed must be a non-negative integer, got {run_seed!r}")
        dt = float(self.scenario["control_period"])
        repeat = round(decision_period / dt)
        if repeat < 1 or abs(repeat * dt - decision_period) > 1e-9:
            raise ValueError(f"decision_period {decision_period} s must be a whole multiple of "
                             f"the scenario's control period {dt} s")
        decisions = int(round(episode_seconds / decision_period))
        if decisions < 1:
            raise ValueError(f"episode_seconds {episode_seconds} is shorter than one decision "
                             f"period {decision_period}")
        self.run_seed = int(run_seed)
        self.decision_period = float(decision_period)
        self.physics_period = dt
        self.action_repeat = int(repeat)
        self.max_decisions = decisions
        self.observation_kind = observation
        self.reward_kind = reward
        self.balance_weight = float(balance_weight)
        self.balance_angle_margin = float(balance_angle_margin)
        self.balance_rate_margin = float(balance_rate_margin)
        self.upright_start_prob = float(upright_start_prob)
        # The nominal pendulum: its force limit scales the action, as in the benchmark's
        # controller, whatever the trial's parameter errors.
        nominal = DIPSwingUpEnv(**env_kwargs(trial_scenario(self.scenario, self.run_seed, 0), {}))
        self.n_links = nominal.n_links
        self.force_limit = float(nominal.nominal_params.force_limit)
        nominal.close()
        dim = observation_dim(observation, self.n_links)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (dim,), np.float64)
        self.action_space = gym.spaces.Box(np.float32(-1.0), np.float32(1.0), (1,), np.float32)
        self._observer = EncoderObserver(self.n_links, self.decision_period)
        self.episode = -1
        self._env = None

    @property
    def unwrapped_rig(self) -> DIPSwingUpEnv:
        """The current episode's ``DIPSwingUp-v0`` (at the scenario's control period)."""
        if self._env is None:
            raise RuntimeError("reset the environment first")
        return self._env

    def _observe(self, env_obs):
        if self.observation_kind == "env":
            return np.asarray(env_obs, float)
        return self._observer.observe(env_obs, self._previous_action)

    def reset(self, *, seed=None, options=None):
        """Start the next trial of the run seed (with ``seed``: trial 0 of a new run seed).

        Parameters
        ----------
        seed : int, optional
            A training seed in [0, 10^6): the episodes become the trials of run
            seed :func:`training_run_seed` (``seed``), from trial 0.
        options : dict, optional
            ``{"state": x0}`` starts from the paper state x0 (no upright draw).

        Returns
        -------
        observation : ndarray, shape (3N+2,) or (3N+3,)
        info : dict
            The environment's, with ``"trial"`` (the trial index) and ``"run_seed"``.
        """
        super().reset(seed=seed)
        if seed is not None:
            self.run_seed = training_run_seed(seed)
            self.episode = -1
        if self._env is not None:
            self._env.close()
        self.episode += 1
        s, k = self.run_seed, self.episode
        trial = trial_scenario(self.scenario, s, k)
        self._env = DIPSwingUpEnv(**env_kwargs(trial, trial_scales(trial, s, k)))
        # The trial's push, applied by the environment as in the benchmark.
        push = {"push": trial_pulse(trial, s, k)}
        obs, info = self._env.reset(seed=s + k, options=push)
        if options:
            obs, info = self._env.reset(options={**options, **push})
        elif self.upright_start_prob > 0 or self.catch_start[0] > 0:
            start = _start_state(np.random.default_rng([s, k, 4]), self.n_links,
                                 self.upright_start_prob, self.catch_start)
            if start is not None:
                obs, info = self._env.reset(options={"state": start, **push})
        self._decisions = 0
        self._previous_action = 0.0
        self._observer.reset()
        info = {**info, "trial": k, "run_seed": s}
        return self._observe(obs), info

    def step(self, action):
        """Hold one action in [-1, 1] over the benchmark steps of a decision period.

        Returns
        -------
        observation, reward, terminated, truncated, info
            ``reward`` is the mean over the repeated steps of the environment's
            reward plus ``balance_weight`` times the bonus; ``terminated`` when the
            cart leaves the track; ``info`` is the last step's, with the mean
            bonus in ``info["reward_terms"]["balance"]``.
        """
        env = self.unwrapped_rig
        a = float(np.clip(float(np.asarray(action, float).reshape(-1)[0]), -1.0, 1.0))
        # The force as PolicyController computes it, cast as run_trial sends it.
        force = np.array([a * self.force_limit], np.float32)
        total = bonus_sum = 0.0
        terminated = False
        for _ in range(self.action_repeat):
            obs, reward, terminated, _, info = env.step(force)
            bonus = 0.0
            if self.reward_kind == "balance":
                bonus = balance_bonus(info["state"], self.n_links, self.balance_angle_margin,
                                      self.balance_rate_margin)
            total += float(reward) + self.balance_weight * bonus
            bonus_sum += bonus
            if terminated:
                break
        self._decisions += 1
        self._previous_action = a
        info["reward_terms"] = {**info["reward_terms"], "balance": bonus_sum / self.action_repeat}
        truncated = not terminated and self._decisions >= self.max_decisions
        return (self._observe(obs), total / self.action_repeat, bool(terminated), truncated,
                info)

    def close(self):
        if self._env is not None:
            self._env.close()
            self._env = None


#: The settings both training envs take as keywords: the reward and the start states.
_REWARD_AND_START_KEYS = ("reward", "balance_weight", "balance_angle_margin",
                          "balance_rate_margin", "upright_start_prob", "catch_start_prob",
                          "catch_start_angle", "catch_start_rate")


def _reward_and_start_settings(settings: dict) -> dict:
    return {key: settings[key] for key in _REWARD_AND_START_KEYS}


def make_training_env(env_settings: dict | None = None, *, seed: int | None = None,
                      monitor_file: str | None = None):
    """One training environment: ``DIPSwingUp-v0``, the wrapper, actions in [-1, 1], Monitor.

    Parameters
    ----------
    env_settings : dict, optional
        Keys of :data:`controllers.rl.config.ENV_DEFAULTS` (missing ones take
        their default), among them ``pendulum``, the pendulum of the
        environment (default ``"dip"``).
    seed : int, optional
        Seeds the environment's generator and the action space (for a family, in
        [0, 10^6): it picks the training run seed).
    monitor_file : str, optional
        Prefix of the Monitor CSV (``<monitor_file>.monitor.csv``); None keeps no log.

    Returns
    -------
    stable_baselines3.common.monitor.Monitor
        The wrapped environment; observations of shape (3N+2,) for the N links of
        the pendulum (3N+3 for ``observation: encoders``), actions of shape (1,)
        (the action 1 is the pendulum's ``force_limit``). With ``env.scenario``
        it is a :class:`RigFamilyTrainingEnv` over that family, its episodes the
        trials of run seed :func:`training_run_seed` (``seed``) (0 for None);
        ``reset_noise_scale`` is then the scenario's ``start_noise``.

    Raises
    ------
    ImportError
        Without the ``rl`` extra.
    ValueError
        For an unknown setting, a pendulum that cannot be resolved, or an episode
        shorter than one control period.
    """
    require_rl()
    from stable_baselines3.common.monitor import Monitor

    settings = complete_env_settings(env_settings)
    if settings["scenario"] is not None:
        env = RigFamilyTrainingEnv(
            settings["scenario"], run_seed=training_run_seed(0 if seed is None else seed),
            decision_period=float(settings["control_period"]),
            episode_seconds=float(settings["episode_seconds"]),
            observation=settings["observation"], **_reward_and_start_settings(settings))
        env = Monitor(env, monitor_file)
        if seed is not None:
            env.reset(seed=seed)
            env.action_space.seed(seed)
        return env
    dt = float(settings["control_period"])
    steps = int(round(settings["episode_seconds"] / dt))
    if steps < 1:
        raise ValueError(f"episode_seconds {settings['episode_seconds']} is shorter than one "
                         f"control period {dt}")
    env = gym.make("DIPSwingUp-v0", pendulum=settings["pendulum"], control_period=dt,
                   max_episode_steps=steps, reset_noise_scale=settings["reset_noise_scale"])
    env = SwingUpTrainingWrapper(env, **_reward_and_start_settings(settings))
    env = gym.wrappers.RescaleAction(env, min_action=np.float32(-1.0), max_action=np.float32(1.0))
    env = Monitor(env, monitor_file)
    if seed is not None:
        env.reset(seed=seed)
        env.action_space.seed(seed)
    return env
