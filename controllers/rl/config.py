"""Configuration of the RL baseline: the optional extra, the algorithms, hyperparameters, env settings.

The hyperparameters of each algorithm live in a commented YAML file,
``controllers/rl/hyperparams/<algo>.yml`` (``sbx-crossq`` in ``sbx_crossq.yml``),
in the rl-baselines3-zoo manner: the keys under ``env`` configure the training
environment (:data:`ENV_DEFAULTS`), the keys of :data:`NON_SB3_KEYS` configure
the run, and everything else goes to the constructor of the algorithm's class
(Stable-Baselines3, sb3-contrib or SBX, :func:`algorithm_class`). A file may name
its algorithm (``algo: sbx-crossq``): it is then the default algorithm of that
file, and another one is refused.

Nothing here imports PyTorch, Stable-Baselines3 or JAX before a function needs them.
"""

from __future__ import annotations

from pathlib import Path

from dip_env.model import DEFAULT_PENDULUM, PendulumFileError, pendulum_record

from .observation import OBSERVATIONS

__all__ = ["ALGORITHMS", "SB3_ALGORITHMS", "SBX_ALGORITHMS", "INSTALL_HINT", "HYPERPARAMS_DIR",
           "ENV_DEFAULTS", "NON_SB3_KEYS", "require_rl", "require_sbx", "algorithm_class",
           "hyperparams_file", "complete_env_settings", "load_hyperparams"]

#: The PyTorch trainers: Stable-Baselines3 (SAC, PPO) and sb3-contrib (TQC).
SB3_ALGORITHMS = ("sac", "tqc", "ppo")

#: The JAX trainers of SBX (the ``sbx-rl`` package, Stable-Baselines3's API on JAX).
#: ``sbx-droq`` is SBX's SAC in the DroQ configuration (dropout and layer norm in the
#: critics, 20 critic updates per env step), which is how SBX provides DroQ.
SBX_ALGORITHMS = ("sbx-sac", "sbx-tqc", "sbx-crossq", "sbx-droq")

ALGORITHMS = SB3_ALGORITHMS + SBX_ALGORITHMS

INSTALL_HINT = 'pip install torch==2.13.0 && pip install ".[rl]"'

#: The shipped per-algorithm YAML files.
HYPERPARAMS_DIR = Path(__file__).resolve().parent / "hyperparams"

#: Environment settings of the training wrapper and their defaults. ``pendulum`` is a
#: shipped name, a YAML/JSON parameter file (relative to the working directory) or a
#: mapping of its fields (:func:`dip_env.model.resolve_pendulum`). ``scenario`` None
#: trains on the nominal environment at ``control_period``; a robustness scenario (a
#: shipped name such as ``lab``, a file, or a mapping) trains with domain randomisation
#: over it (:class:`controllers.rl.training_env.RigFamilyTrainingEnv`): each episode a
#: rig drawn as the benchmark draws a trial, simulated at the scenario's control period,
#: with ``control_period`` the policy's decision period. ``observation`` is one of
#: :data:`controllers.rl.observation.OBSERVATIONS`; ``"encoders"`` needs a scenario.
ENV_DEFAULTS = {
    "pendulum": DEFAULT_PENDULUM,
    "control_period": 0.02,
    "episode_seconds": 8.0,
    "reward": "balance",
    "balance_weight": 1.0,
    "balance_angle_margin": 0.3,
    "balance_rate_margin": 2.0,
    "upright_start_prob": 0.0,
    "catch_start_prob": 0.0,
    "catch_start_angle": 1.0,
    "catch_start_rate": 5.0,
    "reset_noise_scale": 0.01,
    "scenario": None,
    "observation": "env",
}

#: Hyperparameter keys that configure the run rather than the algorithm's constructor.
NON_SB3_KEYS = ("algo", "env", "n_timesteps", "n_envs", "vec_env", "normalize", "eval")


def require_rl():
    """Import and return ``(torch, stable_baselines3)``, or explain how to install them.

    Returns
    -------
    tuple of module
        ``(torch, stable_baselines3)``.

    Raises
    ------
    ImportError
        When PyTorch, Stable-Baselines3 or sb3-contrib is missing, with the
        install command in the message.
    """
    try:
        import sb3_contrib  # noqa: F401
        import stable_baselines3
        import torch
    except ImportError as exc:
        raise ImportError(f"the RL baseline needs the optional 'rl' extra (PyTorch, "
                          f"Stable-Baselines3, sb3-contrib), which is not installed "
                          f"({exc}). Install it with: {INSTALL_HINT}") from exc
    return torch, stable_baselines3


def require_sbx():
    """Import and return ``(jax, sbx)``, or explain how to install them.

    Returns
    -------
    tuple of module
        ``(jax, sbx)``.

    Raises
    ------
    ImportError
        When the ``rl`` extra or its JAX part (``jax``, ``sbx-rl``) is missing,
        with the install command in the message.
    """
    require_rl()
    try:
        import jax
        import sbx
    except ImportError as exc:
        raise ImportError(f"the SBX trainers need JAX and SBX (jax, sbx-rl, in the optional "
                          f"'rl' extra), which are not installed ({exc}). Install them with: "
                          f"{INSTALL_HINT}") from exc
    return jax, sbx


def algorithm_class(algo: str):
    """The class that trains (and loads) an algorithm.

    Parameters
    ----------
    algo : str
        One of :data:`ALGORITHMS`.

    Returns
    -------
    type
        ``stable_baselines3.SAC``, ``sb3_contrib.TQC``, ``stable_baselines3.PPO``,
        or SBX's ``sbx.SAC`` (``sbx-sac`` and ``sbx-droq``), ``sbx.TQC``,
        ``sbx.CrossQ``.

    Raises
    ------
    ImportError
        Without the ``rl`` extra (see :func:`require_rl`, :func:`require_sbx`).
    ValueError
        For an unknown algorithm.
    """
    if algo not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algo!r}; choose one of {ALGORITHMS}")
    require_rl()
    if algo == "sac":
        from stable_baselines3 import SAC

        return SAC
    if algo == "ppo":
        from stable_baselines3 import PPO

        return PPO
    if algo == "tqc":
        from sb3_contrib import TQC

        return TQC
    _, sbx = require_sbx()
    return {"sbx-sac": sbx.SAC, "sbx-droq": sbx.SAC, "sbx-tqc": sbx.TQC,
            "sbx-crossq": sbx.CrossQ}[algo]


def hyperparams_file(algo: str) -> Path:
    """The shipped hyperparameter file of an algorithm (``sbx-crossq``: ``sbx_crossq.yml``).

    Parameters
    ----------
    algo : str
        One of :data:`ALGORITHMS`.

    Returns
    -------
    Path
        ``HYPERPARAMS_DIR / "<algo with - as _>.yml"``.

    Raises
    ------
    ValueError
        For an unknown algorithm.
    """
    if algo not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algo!r}; choose one of {ALGORITHMS}")
    return HYPERPARAMS_DIR / f"{algo.replace('-', '_')}.yml"


def complete_env_settings(overrides: dict | None = None) -> dict:
    """The training-environment settings: :data:`ENV_DEFAULTS` updated by ``overrides``.

    Parameters
    ----------
    overrides : dict, optional
        Some keys of :data:`ENV_DEFAULTS` with their values.

    Returns
    -------
    dict
        A new dictionary with every key of :data:`ENV_DEFAULTS`; ``pendulum`` is
        resolved to its portable form, ``{"name": ..., **fields}``
        (:func:`dip_env.model.pendulum_record`), so that a saved configuration
        names the same pendulum wherever it is read; likewise ``scenario``, when
        given, is the validated scenario (every key, ranges kept), carried to the
        settings' pendulum with its imperfections scaled to it
        (:func:`dip_env.bench.with_pendulum` with ``scaled=True``; unchanged on the
        scenario's own pendulum).

    Raises
    ------
    ValueError
        For ``overrides`` that is not a dictionary, a key that
        :data:`ENV_DEFAULTS` does not have (a misspelt setting
        would otherwise be ignored silently), a pendulum or scenario that cannot
        be resolved, an unknown observation kind, or ``"encoders"`` without a
        scenario (the nominal environment has no encoder model).
    """
    overrides = {} if overrides is None else overrides
    if not isinstance(overrides, dict):
        raise ValueError(f"env settings must be a mapping, got {type(overrides).__name__}")
    unknown = set(overrides) - set(ENV_DEFAULTS)
    if unknown:
        raise ValueError(f"unknown env settings {sorted(unknown)}; known: {sorted(ENV_DEFAULTS)}")
    settings = {**ENV_DEFAULTS, **overrides}
    try:
        settings["pendulum"] = pendulum_record(settings["pendulum"])
    except PendulumFileError as exc:
        raise ValueError(f"env setting 'pendulum': {exc}") from exc
    if settings["observation"] not in OBSERVATIONS:
        raise ValueError(f"env setting 'observation' must be one of {OBSERVATIONS}, "
                         f"got {settings['observation']!r}")
    if settings["scenario"] is not None:
        from dip_env.bench import load_scenario, validate_scenario, with_pendulum

        scenario = settings["scenario"]
        try:
            scenario = (validate_scenario(dict(scenario)) if isinstance(scenario, dict)
                        else load_scenario(scenario))
            settings["scenario"] = with_pendulum(scenario, settings["pendulum"], scaled=True)
        except ValueError as exc:
            raise ValueError(f"env setting 'scenario': {exc}") from exc
    elif settings["observation"] == "encoders":
        raise ValueError("env setting 'observation': 'encoders' needs a 'scenario' (the "
                         "encoders, their noise and quantisation are the scenario's)")
    return settings


def load_hyperparams(algo: str | None, path=None) -> dict:
    """The hyperparameters of one algorithm: the shipped YAML, or the file ``path``.

    Parameters
    ----------
    algo : str or None
        One of :data:`ALGORITHMS`; None takes the file's ``algo`` key, or
        ``"sac"`` for a file without one.
    path : str or Path, optional
        A YAML file with the same layout as the shipped ones, or the stem of a
        shipped one (``"sac_lab"``: domain randomisation over the ``lab`` rigs,
        encoders only) when no such file exists; default the algorithm's file
        (:func:`hyperparams_file`).

    Returns
    -------
    dict
        With ``env`` completed from :data:`ENV_DEFAULTS` and ``algo`` the
        algorithm.

    Raises
    ------
    ValueError
        For an unknown algorithm, a missing file, a file that is not a YAML
        mapping, an unknown env setting, or a file whose ``algo`` is not ``algo``
        (its settings are another class's constructor arguments).
    """
    import yaml

    if algo is not None and algo not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algo!r}; choose one of {ALGORITHMS}")
    if path is None:
        path = hyperparams_file(algo or "sac")
    else:
        path = Path(path)
        shipped = HYPERPARAMS_DIR / f"{path}.yml"
        if not path.is_file() and path.suffix == "" and shipped.is_file():
            path = shipped
        if not path.is_file():
            shipped_names = sorted(p.stem for p in HYPERPARAMS_DIR.glob("*.yml"))
            raise ValueError(f"hyperparameter file {path} does not exist (shipped: "
                             f"{', '.join(shipped_names)})")
    hp = yaml.safe_load(path.read_text())
    if not isinstance(hp, dict):
        raise ValueError(f"hyperparameters in {path.name} must be a YAML mapping, "
                         f"got {type(hp).__name__}")
    own = hp.get("algo")
    if own is not None and own not in ALGORITHMS:
        raise ValueError(f"hyperparameters in {path.name}: unknown algo {own!r}; choose one "
                         f"of {ALGORITHMS}")
    if own is not None and algo is not None and own != algo:
        raise ValueError(f"hyperparameters in {path.name} are for {own}, not {algo}: use "
                         f"--algo {own}, or another file")
    hp["algo"] = algo or own or "sac"
    hp["env"] = complete_env_settings(hp.get("env"))
    return hp
