"""Pendulum parameter files: a cart-pendulum described in YAML or JSON.

A file holds the fields of :class:`dip_env.model.PendulumParams` (SI units), and may
add ``name``, ``description`` and ``source`` for people to read::

    name: dip
    description: the paper's double inverted pendulum
    cart_mass: 0.8                      # M (kg)
    link_masses: [0.853, 0.510]         # m_i (kg)
    com_distances: [0.215, 0.223]       # a_i, joint i to the centre of mass of link i (m)
    joint_distances: [0.323]            # l_i, joint i to joint i+1 (m), N-1 entries
    inertias: [0.013, 0.019]            # I_i about the centre of mass (kg m^2)
    joint_damping: [0.005, 0.005]       # c_i on the relative rate (N m s/rad)
    force_limit: 80.0                   # N
    track_half_length: 1.0              # m

A file gives every field that describes the mechanism (:data:`REQUIRED_FIELDS`): the
:class:`PendulumParams` defaults are the paper's DIP, and a link's mass, inertia or damping
taken from it would describe another pendulum without a word. ``link_lengths`` (drawn to
the next joint, the last link to twice its centre of mass), ``cart_damping`` (0) and
``gravity`` (9.81 m/s^2) may be left out, and ``joint_distances`` for a single link.
Shipped files, by name:
``dip`` (the paper's pendulum, the default) and ``tip`` (a triple pendulum);
:func:`pendulum_names` lists them.
"""

from __future__ import annotations

import dataclasses
import json
from functools import lru_cache
from importlib import resources
from pathlib import Path

from .params import PendulumParams

__all__ = ["load_pendulum", "save_pendulum", "pendulum_names", "resolve_pendulum", "params_from_mapping",
           "pendulum_record", "DEFAULT_PENDULUM", "REQUIRED_FIELDS", "PendulumFileError"]

#: The pendulum every command and environment uses unless told otherwise.
DEFAULT_PENDULUM = "dip"

#: Keys a file may hold beyond the fields of PendulumParams (labels only).
_LABELS = ("name", "description", "source")

#: The fields a pendulum file or mapping must give (``joint_distances`` only for N > 1): their
#: defaults are the paper's DIP, which would silently stand in for another pendulum's values.
REQUIRED_FIELDS = ("cart_mass", "link_masses", "com_distances", "joint_distances", "inertias",
                   "joint_damping", "force_limit", "track_half_length")


class PendulumFileError(ValueError):
    """A pendulum name or file that cannot be read as valid parameters."""


def _folder():
    return resources.files("dip_env") / "pendulums"


def pendulum_names() -> list[str]:
    """Names of the pendulum files shipped with the package."""
    return sorted(p.name[:-5] for p in _folder().iterdir() if p.name.endswith(".yaml"))


def _parse(text: str, where: str, yaml_syntax: bool) -> dict:
    try:
        if yaml_syntax:
            import yaml

            data = yaml.safe_load(text)
        else:
            data = json.loads(text)
    except Exception as exc:  # the parse errors of either library
        raise PendulumFileError(f"cannot parse pendulum file {where}: {exc}") from exc
    if not isinstance(data, dict):
        raise PendulumFileError(f"pendulum file {where} must hold a mapping of parameter fields, "
                                f"got {type(data).__name__}")
    return data


def params_from_mapping(data: dict, where: str = "mapping") -> PendulumParams:
    """Validated parameters from the fields of a parsed file.

    Raises
    ------
    PendulumFileError
        For unknown keys (with the known ones listed), missing ones of
        :data:`REQUIRED_FIELDS`, or values that :class:`PendulumParams` rejects (negative
        mass, wrong number of entries, ...).
    """
    fields = {f.name for f in dataclasses.fields(PendulumParams)}
    unknown = set(data) - fields - set(_LABELS)
    if unknown:
        raise PendulumFileError(f"pendulum {where}: unknown keys {sorted(unknown)}; known: "
                                f"{sorted(fields)} (and the labels {list(_LABELS)})")
    masses = data.get("link_masses")
    single_link = isinstance(masses, (list, tuple)) and len(masses) == 1
    missing = [k for k in REQUIRED_FIELDS
               if k not in data and not (k == "joint_distances" and single_link)]
    if missing:
        raise PendulumFileError(f"pendulum {where}: missing {missing}; a pendulum gives every "
                                f"one of {list(REQUIRED_FIELDS)} (only link_lengths, "
                                f"cart_damping and gravity have defaults)")
    given = {k: v for k, v in data.items() if k in fields}
    if single_link:
        given.setdefault("joint_distances", ())
    try:
        return PendulumParams(**given)
    except (TypeError, ValueError) as exc:
        raise PendulumFileError(f"pendulum {where}: {exc}") from exc


def load_pendulum(name_or_path) -> PendulumParams:
    """Parameters of a shipped pendulum by name, or from a YAML or JSON file.

    Parameters
    ----------
    name_or_path : str or os.PathLike
        A name from :func:`pendulum_names`, or a path ending in ``.yaml``, ``.yml``
        or ``.json`` (or any existing file, read as YAML, which also reads JSON).

    Returns
    -------
    PendulumParams

    Raises
    ------
    PendulumFileError
        For an unknown name, a missing or unparsable file, or invalid parameters;
        the message names the file and what was wrong.
    """
    path = Path(str(name_or_path))
    if path.suffix in (".json", ".yaml", ".yml") or path.exists():
        if not path.is_file():
            raise PendulumFileError(f"pendulum file {path} does not exist")
        return params_from_mapping(_parse(path.read_text(), str(path), path.suffix != ".json"),
                                   f"file {path}")
    names = pendulum_names()
    if str(name_or_path) not in names:
        raise PendulumFileError(f"unknown pendulum {name_or_path!r}: give a YAML/JSON file or "
                                f"one of {names}")
    text = (_folder() / f"{name_or_path}.yaml").read_text()
    return params_from_mapping(_parse(text, f"{name_or_path}.yaml", True), f"{name_or_path!r}")


@lru_cache(maxsize=1)
def shipped_pendulums() -> tuple:
    """``((name, PendulumParams), ...)`` of every shipped pendulum (:func:`pendulum_names`),
    read once."""
    return tuple((name, load_pendulum(name)) for name in pendulum_names())


def is_shipped(params: PendulumParams) -> bool:
    """Whether ``params`` are exactly those of a shipped pendulum (:func:`pendulum_names`).

    Parameters
    ----------
    params : PendulumParams
    """
    return any(other == params for _, other in shipped_pendulums())


def resolve_pendulum(pendulum) -> PendulumParams:
    """A :class:`PendulumParams` from what a user may pass as a pendulum.

    Parameters
    ----------
    pendulum : None, str, os.PathLike, dict or PendulumParams
        None for :data:`DEFAULT_PENDULUM`; a name or file for :func:`load_pendulum`;
        a dict of fields; or the parameters themselves.
    """
    if pendulum is None:
        return load_pendulum(DEFAULT_PENDULUM)
    if isinstance(pendulum, PendulumParams):
        return pendulum
    if isinstance(pendulum, dict):
        return params_from_mapping(pendulum)
    if isinstance(pendulum, (str, Path)) or hasattr(pendulum, "__fspath__"):
        return load_pendulum(pendulum)
    raise PendulumFileError(f"a pendulum is a name, a file, a dict of fields or a "
                            f"PendulumParams, got {type(pendulum).__name__}")


def pendulum_record(pendulum) -> dict:
    """The portable form of a pendulum: its name and every parameter field.

    This is what a scenario or a saved configuration records, so that it means the
    same pendulum on another machine or in another working directory, where a file
    named by a relative path would not exist.

    Parameters
    ----------
    pendulum : None, str, os.PathLike, dict or PendulumParams
        As for :func:`resolve_pendulum`.

    Returns
    -------
    dict
        ``{"name": ..., **params.to_dict()}`` (SI units), which
        :func:`resolve_pendulum` reads back to equal parameters. The name is the
        shipped name, the file's stem, a mapping's own ``name``, or ``"custom"``
        for parameters without one.

    Raises
    ------
    PendulumFileError
        As :func:`resolve_pendulum`.
    """
    params = resolve_pendulum(pendulum)
    if pendulum is None:
        label = DEFAULT_PENDULUM
    elif isinstance(pendulum, dict):
        label = pendulum.get("name")
    elif isinstance(pendulum, PendulumParams):
        label = None
    else:
        label = Path(str(pendulum)).stem
    return {"name": label or "custom", **params.to_dict()}


def save_pendulum(params: PendulumParams, path, *, name: str | None = None,
                  description: str | None = None) -> Path:
    """Write parameters as a pendulum file (YAML for .yaml/.yml, else JSON).

    The file reads back to equal parameters with :func:`load_pendulum`.
    """
    data = {}
    if name is not None:
        data["name"] = name
    if description is not None:
        data["description"] = description
    data.update(params.to_dict())
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix in (".yaml", ".yml"):
        import yaml

        path.write_text(yaml.safe_dump(data, sort_keys=False))
    else:
        path.write_text(json.dumps(data, indent=2) + "\n")
    return path
