"""Tuned settings as data: one folder of files per shipped pendulum, one file per topic.

A controller's or solver's tuned choices (weights, excursions, leads, identification times,
dither, balance, mesh spacing) live in a frozen settings dataclass of its own module, with
defaults for a pendulum nobody tuned. The values tuned for a shipped pendulum live in
``controllers/tuned/<pendulum>/<topic>.yaml``, each file saying what the values were tuned on
and with which command::

    tuned_on: 400 tuning trials of tip-realistic (run seeds 1000, 3000) ...
    command: python benchmarks/tip_levers.py ...
    why: what was tried and why these values won (optional)
    values:
      excursions: {e_x: 0.4311, e_th: 0.05, ...}

:func:`load_settings` builds the settings object of a pendulum: from its own file when the
pendulum is a shipped one (by content, not by name), else from the file of the shipped
pendulum with the same number of links, else the dataclass defaults.
:func:`tuned_values` says which file, if any, that was.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from typing import Any, Mapping, TypeVar

from dip_env.model import PendulumParams, load_pendulum, pendulum_names

__all__ = ["TunedValues", "SettingsError", "tuned_values", "load_settings", "settings_from_mapping",
           "tuned_topics"]

S = TypeVar("S")


class SettingsError(ValueError):
    """A settings file or mapping that does not hold valid settings."""


@dataclass(frozen=True)
class TunedValues:
    """The tuned values of one topic for one pendulum, and where they came from.

    Attributes
    ----------
    values : Mapping
        The file's ``values``: keyword arguments of the topic's settings dataclass.
    pendulum : str
        The shipped pendulum whose file it is.
    topic : str
        The file's stem (``"tvlqr"``, ``"rig"``, ...).
    tuned_on : str
        What the values were tuned on.
    command : str
        The command that measured them.
    why : str
        What was tried and why these values won ("" if the file says nothing).
    own : bool
        True when the file is the pendulum's own; False when it was borrowed from the shipped
        pendulum with the same number of links.
    """

    values: Mapping
    pendulum: str
    topic: str
    tuned_on: str
    command: str
    why: str
    own: bool


def _folder(pendulum: str):
    return resources.files("controllers") / "tuned" / pendulum


@lru_cache(maxsize=None)
def _read(pendulum: str, topic: str) -> dict | None:
    import yaml

    path = _folder(pendulum) / f"{topic}.yaml"
    if not path.is_file():
        return None
    where = f"controllers/tuned/{pendulum}/{topic}.yaml"
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise SettingsError(f"{where}: not valid YAML: {exc}") from exc
    missing = [k for k in ("tuned_on", "command", "values") if k not in (data or {})]
    if missing or not isinstance(data.get("values"), dict):
        raise SettingsError(f"{where}: needs the keys tuned_on, command and values (a mapping); "
                            f"missing {missing}")
    extra = sorted(set(data) - {"tuned_on", "command", "why", "values"})
    if extra:
        raise SettingsError(f"{where}: unknown keys {extra}")
    return data


@lru_cache(maxsize=None)
def _shipped() -> tuple:
    return tuple((name, load_pendulum(name)) for name in pendulum_names())


def tuned_topics(pendulum: str) -> list[str]:
    """The topics with a tuned file for a shipped pendulum."""
    folder = _folder(pendulum)
    if not folder.is_dir():
        return []
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".yaml"))


def tuned_values(params: PendulumParams, topic: str) -> TunedValues | None:
    """The tuned values of ``topic`` that apply to a pendulum, or None.

    Parameters
    ----------
    params : PendulumParams
        The pendulum. A shipped pendulum (equal in every parameter) gets its own file; any
        other gets the file of the shipped pendulum with as many links, if there is one.
    topic : str
        The file's stem.
    """
    own = [name for name, shipped in _shipped() if shipped == params]
    same_links = [name for name, shipped in _shipped() if shipped.n_links == params.n_links]
    for names, is_own in ((own, True), (same_links, False)):
        for name in names:
            data = _read(name, topic)
            if data is not None:
                return TunedValues(values=data["values"], pendulum=name, topic=topic,
                                   tuned_on=str(data["tuned_on"]), command=str(data["command"]),
                                   why=str(data.get("why", "")), own=is_own)
    return None


def _frozen(value):
    """Lists from YAML become tuples and mappings read-only copies, so settings stay hashable."""
    if isinstance(value, Mapping):
        return {k: _frozen(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return tuple(_frozen(v) for v in value)
    return value


def settings_from_mapping(cls: type[S], data: Mapping[str, Any], where: str = "settings") -> S:
    """An instance of the settings dataclass ``cls`` from a mapping of its fields.

    Raises
    ------
    SettingsError
        For an unknown key (the known ones listed) or a value the dataclass rejects.
    """
    known = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise SettingsError(f"{where}: unknown {cls.__name__} keys {unknown}; known: {known}")
    try:
        return cls(**{k: _frozen(v) for k, v in data.items()})
    except (TypeError, ValueError) as exc:
        raise SettingsError(f"{where}: {exc}") from exc


def load_settings(cls: type[S], params: PendulumParams, topic: str) -> S:
    """The settings of ``topic`` for a pendulum: its tuned file's values, else the defaults.

    Parameters
    ----------
    cls : type
        A frozen settings dataclass whose fields the file's ``values`` set.
    params : PendulumParams
        The pendulum (see :func:`tuned_values` for which file applies).
    topic : str
        The file's stem.
    """
    tuned = tuned_values(params, topic)
    if tuned is None:
        return cls()
    return settings_from_mapping(cls, tuned.values,
                                 f"controllers/tuned/{tuned.pendulum}/{topic}.yaml")
