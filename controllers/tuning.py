"""Tuned settings as data: one folder of files per shipped pendulum, one file per topic.

A controller's or solver's tuned choices (weights, excursions, leads, identification times,
dither, balance, mesh spacing) live in a frozen settings dataclass of its own module, with
defaults for a shipped pendulum without a file. The values tuned for a shipped pendulum live in
``controllers/tuned/<pendulum>/<topic>.yaml``, each file saying what the values were tuned on
and with which command::

    tuned_on: 400 tuning trials of tip-realistic (run seeds 1000, 3000) ...
    command: python benchmarks/tip_levers.py ...
    why: what was tried and why these values won (optional)
    values:
      excursions: {e_x: 0.4311, e_th: 0.05, ...}

:func:`load_settings` builds the settings object of a pendulum. A shipped pendulum (by
content, not by name) gets its own file, or the dataclass defaults for a topic it has no file
of. Any other pendulum gets its settings *derived* from those of the *reference*, the shipped
pendulum closest in number of links (the more links on a tie): the settings class's
``derived(params, reference, tuned)`` classmethod scales the reference's settings by the rules
of :mod:`controllers.derived` (forces by the weight, rates by the natural frequency, times by
its inverse, cart distances by the track); a class without one takes the reference's settings
unchanged. :func:`tuned_values` says which file the values come from and
:func:`settings_with_origin` how they were obtained (``"own file"``, ``"derived from dip's by
rule"``, ...).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from typing import Any, Mapping, TypeVar

from dip_env.model import PendulumParams, shipped_pendulums

__all__ = ["TunedValues", "SettingsError", "tuned_values", "load_settings", "settings_from_mapping",
           "settings_with_origin", "reference_pendulum", "tuned_topics"]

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
        True when the file is the pendulum's own; False when it is the reference's
        (:func:`reference_pendulum`), from which the pendulum's settings are derived.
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


def tuned_topics(pendulum: str) -> list[str]:
    """The topics with a tuned file for a shipped pendulum."""
    folder = _folder(pendulum)
    if not folder.is_dir():
        return []
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".yaml"))


def reference_pendulum(params: PendulumParams) -> tuple[str, PendulumParams]:
    """The shipped pendulum a pendulum's settings are derived from, by name and parameters.

    The shipped pendulum itself for a shipped one; else the one closest in number of links,
    the one with more links on a tie (a four-link pendulum: the triple's; any two-link: the
    DIP's).
    """
    shipped = shipped_pendulums()
    for name, other in shipped:
        if other == params:
            return name, other
    return min(shipped, key=lambda item: (abs(item[1].n_links - params.n_links),
                                          -item[1].n_links))


def tuned_values(params: PendulumParams, topic: str) -> TunedValues | None:
    """The tuned file of ``topic`` that applies to a pendulum, or None.

    Parameters
    ----------
    params : PendulumParams
        The pendulum. A shipped pendulum (equal in every parameter) gets its own file, or
        None if it has none; any other the file of its :func:`reference_pendulum` (``own``
        False: the values the pendulum's settings are derived from), or None.
    topic : str
        The file's stem.
    """
    name, reference = reference_pendulum(params)
    data = _read(name, topic)
    if data is None:
        return None
    return TunedValues(values=data["values"], pendulum=name, topic=topic,
                       tuned_on=str(data["tuned_on"]), command=str(data["command"]),
                       why=str(data.get("why", "")), own=reference == params)


def _frozen(value):
    """Lists from YAML become tuples (and mappings copies), so a settings object compares equal
    to one written in Python and shares nothing with the cached file."""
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


def _reference_settings(cls: type[S], name: str, topic: str) -> tuple[S, str]:
    """A shipped pendulum's settings of ``topic`` and where they come from."""
    data = _read(name, topic)
    if data is None:
        return cls(), f"{name}'s defaults"
    where = f"controllers/tuned/{name}/{topic}.yaml"
    return settings_from_mapping(cls, data["values"], where), where


def settings_with_origin(cls: type[S], params: PendulumParams, topic: str) -> tuple[S, str]:
    """The settings of ``topic`` for a pendulum (:func:`load_settings`) and how they were made.

    Parameters
    ----------
    cls : type
        A frozen settings dataclass whose fields the file's ``values`` set; if it has a
        classmethod ``derived(params, reference, tuned)``, that derives the settings of a
        pendulum nobody tuned from the reference's.
    params : PendulumParams
        The pendulum.
    topic : str
        The file's stem.

    Returns
    -------
    settings : cls
    origin : str
        ``"own file controllers/tuned/<name>/<topic>.yaml"`` or ``"defaults (<name> has no
        <topic> file)"`` for a shipped pendulum; ``"derived from <name>'s by rule (<file>)"``
        or ``"<name>'s, unchanged (<cls> has no rule)"`` for any other.
    """
    name, reference = reference_pendulum(params)
    tuned, where = _reference_settings(cls, name, topic)
    if reference == params:
        if where.endswith(".yaml"):
            return tuned, f"own file {where}"
        return tuned, f"defaults ({name} has no {topic} file)"
    derive = getattr(cls, "derived", None)
    if derive is None:
        return tuned, f"{name}'s, unchanged ({cls.__name__} has no rule) ({where})"
    return derive(params, reference, tuned), f"derived from {name}'s by rule ({where})"


def load_settings(cls: type[S], params: PendulumParams, topic: str) -> S:
    """The settings of ``topic`` for a pendulum: its own, or derived from the reference's.

    A shipped pendulum gets its tuned file's values, else the defaults; any other the
    settings derived from its :func:`reference_pendulum`'s by ``cls.derived`` (see
    :func:`settings_with_origin`, which also says which it was).

    Parameters
    ----------
    cls : type
        A frozen settings dataclass whose fields the file's ``values`` set.
    params : PendulumParams
        The pendulum.
    topic : str
        The file's stem.
    """
    return settings_with_origin(cls, params, topic)[0]
