"""A trained policy as a benchmark controller, and the directory format it is saved in.

A trained policy directory holds

==========================  =====================================================
file                        content
==========================  =====================================================
``model.zip``               the model as its library saves it (SB3, sb3-contrib or
                            SBX; no replay buffer)
``obs_normalization.json``  VecNormalize observation statistics (mean, var, clip)
``vecnormalize.pkl``        the same statistics as SB3 pickles them (for resuming)
``rl_config.json``          algorithm, training-env settings (among them the
                            pendulum, by name and every field), seed, steps, timing
==========================  =====================================================

:func:`save_policy` writes it and :func:`load_policy_controller` reads it. The
controller normalises observations itself from ``obs_normalization.json``, so
only the model needs PyTorch and Stable-Baselines3 (and, for the ``sbx-*`` algorithms,
JAX and SBX), loaded on its first action by the class that trained it
(:func:`controllers.rl.config.algorithm_class` of ``rl_config.json``'s ``algo``).
A configuration without ``env.pendulum`` (written before pendulums could be
chosen, like the committed policy's) is of the paper's DIP, ``dip``; one without
``env.observation`` observes the environment's observation as it is (``"env"``),
and one without ``env.scenario`` was trained on the nominal environment.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from dip_env.model import DEFAULT_PENDULUM, PendulumFileError, pendulum_record, resolve_pendulum
from dip_env.bench import scenario_params

from .config import ALGORITHMS, SBX_ALGORITHMS, algorithm_class, require_rl, require_sbx
from .observation import OBSERVATIONS, EncoderObserver

__all__ = ["DEFAULT_POLICY_DIR", "LAB_POLICY_DIR", "PolicyController", "load_policy_controller", "save_policy",
           "save_normalization"]

#: The committed policy (see its README.md for how it was trained).
DEFAULT_POLICY_DIR = Path(__file__).resolve().parent / "policies" / "sac_dip"

#: The committed policy trained with domain randomisation on the ``lab`` family,
#: observing the encoders only (its README.md says how it was made).
LAB_POLICY_DIR = Path(__file__).resolve().parent / "policies" / "crossq_dip_lab"


class PolicyController:
    """A trained policy behind the benchmark's controller interface.

    The policy decides every ``control_period`` seconds (its training period) and
    its force is held in between, whatever the period at which :meth:`act` is
    called: a new action is computed when ``t`` reaches the next multiple of
    ``control_period`` (to 1e-9 s). With a calling period that divides the
    training period this reproduces the training dynamics exactly.

    Parameters
    ----------
    predict : callable
        ``predict(normalized_obs (d,)) -> action in [-1, 1]``, deterministic.
    obs_mean, obs_var : ndarray, shape (d,)
        Observation normalisation statistics; None for no normalisation.
    clip_obs : float
        Normalised observations are clipped to [-clip_obs, clip_obs].
    epsilon : float
        Added to the variance before the square root.
    control_period : float
        Decision period of the policy (s).
    force_limit : float
        Force of the action +1 (N).
    pendulum : None, str, os.PathLike, dict or PendulumParams
        The pendulum the policy was trained on (anything
        :func:`dip_env.model.resolve_pendulum` reads); :meth:`check_scenario`
        refuses any other. None: not known, nothing is checked.
    observation : {"env", "encoders"}
        What the policy was trained on (:mod:`controllers.rl.observation`):
        ``"env"`` passes the environment's observation (3N+2 entries) as it is;
        ``"encoders"`` builds, at each decision, the encoder positions, their
        backward differences over ``control_period`` and the previous action
        (3N+3 entries) from the environment's observation, ignoring its rate
        entries, exactly as the training environment did.

    Attributes
    ----------
    pendulum : PendulumParams or None
        The pendulum the policy was trained on.
    pendulum_name : str or None
        Its name (``"dip"``, ``"tip"``, a file's stem, or ``"custom"``).
    """

    def __init__(self, predict, *, obs_mean=None, obs_var=None, clip_obs=10.0, epsilon=1e-8,
                 control_period=0.02, force_limit=80.0, pendulum=None, observation="env"):
        if not callable(predict):
            raise TypeError(f"predict must be callable, got {type(predict).__name__}")
        if not (control_period > 0 and math.isfinite(control_period)):
            raise ValueError(f"control_period must be a positive number of seconds, "
                             f"got {control_period!r}")
        self._predict = predict
        self.obs_mean = None if obs_mean is None else np.asarray(obs_mean, float)
        self.obs_std = None if obs_var is None else np.sqrt(np.asarray(obs_var, float) + epsilon)
        self.clip_obs = float(clip_obs)
        self.control_period = float(control_period)
        self.force_limit = float(force_limit)
        record = None if pendulum is None else pendulum_record(pendulum)
        self.pendulum = None if record is None else resolve_pendulum(record)
        self.pendulum_name = None if record is None else record["name"]
        if observation not in OBSERVATIONS:
            raise ValueError(f"observation must be one of {OBSERVATIONS}, got {observation!r}")
        self.observation = observation
        self._observer = None
        if observation == "encoders":
            if self.pendulum is None:
                raise ValueError("observation 'encoders' needs the pendulum (its number of links)")
            self._observer = EncoderObserver(self.pendulum.n_links, self.control_period)
        self.reset()

    def check_scenario(self, scenario: dict) -> None:
        """Refuse a scenario whose nominal pendulum is not the one the policy was trained on.

        A policy trained on one pendulum sees observations of another size on a
        pendulum with another number of links, and controls a machine it never
        met on one with other parameters. The scenario's parameter errors
        (``param_scales``, ``param_spread``) are perturbations of its nominal
        pendulum and are not refused.

        Parameters
        ----------
        scenario : dict
            A validated scenario (:func:`dip_env.bench.validate_scenario`).

        Raises
        ------
        ValueError
            When the scenario's pendulum differs from :attr:`pendulum`, naming both.
        """
        if self.pendulum is None:
            return
        theirs = scenario_params(scenario)
        if theirs == self.pendulum:
            return
        their_name = scenario["pendulum"]["name"]
        what = (" with other parameters" if their_name == self.pendulum_name
                else f" ({theirs.n_links} links)")
        raise ValueError(f"the policy was trained on pendulum {self.pendulum_name!r} "
                         f"({self.pendulum.n_links} links); scenario {scenario['name']!r} has "
                         f"pendulum {their_name!r}{what}: a policy runs only on the pendulum "
                         f"it was trained on")

    def reset(self) -> None:
        """Forget the held action: the next :meth:`act` decides afresh."""
        self._next_decision = 0.0
        self._force = 0.0
        self._action = 0.0
        if self._observer is not None:
            self._observer.reset()

    def normalize(self, observation) -> np.ndarray:
        """The observation as the policy saw it in training, shape (d,)."""
        obs = np.asarray(observation, float)
        if self.obs_mean is None:
            return obs
        return np.clip((obs - self.obs_mean) / self.obs_std, -self.clip_obs, self.clip_obs)

    def policy_observation(self, observation) -> np.ndarray:
        """What the policy sees at a decision (before normalisation), shape (d,).

        For ``"encoders"`` this advances the differencing: call it once per decision.
        """
        if self._observer is None:
            return np.asarray(observation, float)
        return self._observer.observe(observation, self._action)

    def act(self, t: float, observation) -> float:
        """Cart force (N) at time ``t`` (s) for the environment observation, shape (3N+2,)."""
        if t >= self._next_decision - 1e-9:
            seen = self.normalize(self.policy_observation(observation))
            action = float(np.asarray(self._predict(seen)).reshape(-1)[0])
            self._action = float(np.clip(action, -1.0, 1.0))
            self._force = self._action * self.force_limit
            while self._next_decision <= t + 1e-9:
                self._next_decision += self.control_period
        return self._force

    @classmethod
    def from_model(cls, model, vec_normalize=None, *, control_period: float,
                   force_limit: float = 80.0, pendulum=None, observation: str = "env"):
        """A controller from an in-memory SB3 model and its VecNormalize (or None).

        Parameters
        ----------
        model : stable_baselines3.common.base_class.BaseAlgorithm
            The model (SB3, sb3-contrib or SBX); its deterministic action is used.
        vec_normalize : stable_baselines3.common.vec_env.VecNormalize, optional
            Its current observation statistics are copied.
        control_period : float
            Decision period of the policy (s).
        force_limit : float
            Force of the action +1 (N).
        pendulum : None, str, os.PathLike, dict or PendulumParams
            The pendulum the model is trained on (None: not known).
        observation : {"env", "encoders"}
            What the model observes (see the class).

        Returns
        -------
        PolicyController
        """
        def predict(obs):
            action, _ = model.predict(obs.astype(np.float32), deterministic=True)
            return action

        kwargs = {}
        if vec_normalize is not None and vec_normalize.norm_obs:
            kwargs = dict(obs_mean=vec_normalize.obs_rms.mean.copy(),
                          obs_var=vec_normalize.obs_rms.var.copy(),
                          clip_obs=vec_normalize.clip_obs, epsilon=vec_normalize.epsilon)
        return cls(predict, control_period=control_period, force_limit=force_limit,
                   pendulum=pendulum, observation=observation, **kwargs)


class _LazyPolicy:
    """``predict`` of a saved model, loaded on first use (so the controller pickles cheaply).

    SB3 models load with PyTorch on one thread; SBX models (``sbx-*``) through SBX's own
    ``load``, which needs JAX.
    """

    def __init__(self, model_path: Path, algo: str):
        self.model_path = Path(model_path)
        self.algo = algo
        self._model = None

    def __call__(self, obs):
        if self._model is None:
            torch, _ = require_rl()
            torch.set_num_threads(1)
            self._model = algorithm_class(self.algo).load(self.model_path, device="cpu")
        action, _ = self._model.predict(obs.astype(np.float32), deterministic=True)
        return action

    def __getstate__(self):
        return {"model_path": self.model_path, "algo": self.algo, "_model": None}


def _policy_dir(path) -> Path:
    path = DEFAULT_POLICY_DIR if path is None else Path(path)
    if path.is_file() and path.suffix == ".zip":
        path = path.parent
    if not path.is_dir():
        raise ValueError(f"policy {path} is neither a directory written by train-rl nor its "
                         f"model.zip")
    for name in ("model.zip", "rl_config.json"):
        if not (path / name).is_file():
            raise ValueError(f"policy directory {path} has no {name}")
    return path


def load_policy_controller(path=None) -> PolicyController:
    """The policy saved in ``path`` (default: the committed one) as a benchmark controller.

    Parameters
    ----------
    path : str or Path, optional
        A directory written by :func:`controllers.rl.train` (or its
        ``model.zip``); default :data:`DEFAULT_POLICY_DIR`.

    Returns
    -------
    PolicyController
        Its ``act(t, observation)`` may be called at any period dividing the
        training period (0.005 s in the benchmark); its ``pendulum`` is the
        training pendulum (``dip`` for a configuration that does not record one)
        and its ``observation`` the configuration's ``env.observation``
        (``"env"`` when it records none).

    Raises
    ------
    ImportError
        Without the ``rl`` extra (or its JAX part, for an ``sbx-*`` policy).
    ValueError
        When the directory lacks the model or its configuration, or the
        configuration's algorithm, pendulum or observation kind is not valid.
    """
    directory = _policy_dir(path)
    # Here rather than at the first action, deep inside a benchmark trial.
    require_rl()
    config = json.loads((directory / "rl_config.json").read_text())
    algo = config.get("algo")
    if algo not in ALGORITHMS:
        raise ValueError(f"policy directory {directory}: rl_config.json algo {algo!r} is not "
                         f"one this version loads ({', '.join(ALGORITHMS)})")
    if algo in SBX_ALGORITHMS:
        require_sbx()
    try:
        pendulum = pendulum_record(config["env"].get("pendulum", DEFAULT_PENDULUM))
    except PendulumFileError as exc:
        raise ValueError(f"policy directory {directory}: rl_config.json env.pendulum: {exc}") \
            from exc
    norm = {}
    norm_file = directory / "obs_normalization.json"
    if norm_file.is_file():
        stats = json.loads(norm_file.read_text())
        norm = dict(obs_mean=stats["mean"], obs_var=stats["var"], clip_obs=stats["clip_obs"],
                    epsilon=stats["epsilon"])
    return PolicyController(_LazyPolicy(directory / "model.zip", algo),
                            control_period=config["env"]["control_period"],
                            force_limit=config.get("force_limit", pendulum["force_limit"]),
                            pendulum=pendulum,
                            observation=config["env"].get("observation", "env"), **norm)


def save_policy(directory: Path, model, vec_normalize, config: dict | None = None) -> None:
    """Write a policy directory (the format of the module docstring).

    Parameters
    ----------
    directory : str or Path
        Created if missing; existing files of the format are overwritten.
    model : stable_baselines3.common.base_class.BaseAlgorithm
        Saved as ``model.zip`` by its own ``save`` (SB3, sb3-contrib or SBX).
    vec_normalize : stable_baselines3.common.vec_env.VecNormalize or None
        Its statistics, when given (see :func:`save_normalization`).
    config : dict, optional
        Written as ``rl_config.json``.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    model.save(directory / "model.zip")
    if vec_normalize is not None:
        save_normalization(directory, vec_normalize)
    if config is not None:
        (directory / "rl_config.json").write_text(json.dumps(config, indent=2) + "\n")


def save_normalization(directory: Path, vec_normalize) -> None:
    """Write the normalisation files of a policy directory.

    ``vecnormalize.pkl`` always; ``obs_normalization.json`` (the observation mean
    and variance, shape (d,), their sample count, ``clip_obs`` and ``epsilon``,
    which :func:`load_policy_controller` reads) only when ``vec_normalize``
    normalises observations, since the controller would otherwise normalise what
    the policy saw raw.

    Parameters
    ----------
    directory : str or Path
        An existing directory.
    vec_normalize : stable_baselines3.common.vec_env.VecNormalize
        The statistics to save.
    """
    directory = Path(directory)
    vec_normalize.save(str(directory / "vecnormalize.pkl"))
    if vec_normalize.norm_obs:
        stats = {"mean": vec_normalize.obs_rms.mean.tolist(),
                 "var": vec_normalize.obs_rms.var.tolist(),
                 "count": float(vec_normalize.obs_rms.count),
                 "clip_obs": float(vec_normalize.clip_obs),
                 "epsilon": float(vec_normalize.epsilon)}
        (directory / "obs_normalization.json").write_text(json.dumps(stats, indent=2) + "\n")
