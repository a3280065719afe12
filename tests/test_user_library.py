"""A library built for a user's pendulum (``dip-swingup library``): where it is kept, and that
``solve`` starts from it."""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import numpy as np
import pytest

from controllers.errors import LibraryFileError
from controllers.optimal.library import (ExtremalLibrary, library_for, shipped_library,
                                         user_library_path)
from controllers.optimal.swingup import solve
from dip_env.model import PendulumParams
from dip_swingup.cli import main

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("DIP_SWINGUP_CACHE", str(tmp_path))
    return tmp_path


def _relabelled(lib: ExtremalLibrary, params: PendulumParams) -> ExtremalLibrary:
    """The DIP's extremals of t_f 2.1-2.3 s filed under another pendulum (a stand-in for a
    built library: their costs are the DIP's, which a solve for a nearby model refines)."""
    keep = np.flatnonzero((lib.tf >= 2.1 - 1e-9) & (lib.tf <= 2.3 + 1e-9))
    arrays = {k: getattr(lib, k)[keep] for k in
              ("tf", "winding", "cost", "direct_cost", "max_residual", "x", "costate", "u")}
    return ExtremalLibrary(arrays, {**lib.metadata, "params": params.to_dict()})


def test_the_path_is_in_the_cache_and_follows_every_parameter(cache):
    dip = PendulumParams()
    path = user_library_path(dip)
    assert path.parent == cache / "extremals" and path.name.startswith("2link-")
    assert user_library_path(dataclasses.replace(dip, cart_mass=0.81)) != path
    assert user_library_path(PendulumParams()) == path


def test_solve_starts_from_a_library_built_for_the_pendulum(cache):
    user = dataclasses.replace(PendulumParams(), cart_mass=0.82)
    assert library_for(user) is None
    _relabelled(shipped_library(), user).save(user_library_path(user))
    lib = library_for(user)
    assert lib is not None and lib.applies_to(user) and lib.tf.min() == pytest.approx(2.1)
    with pytest.warns(RuntimeWarning, match="stored shorter swing-up"):  # the DIP's costs
        trajectory = solve(2.2, user, winding=(1, -1))
    assert trajectory.params == user and trajectory.extra["start"] == "library"
    # The shipped pendulum keeps its shipped library.
    assert library_for(PendulumParams()) is shipped_library()


def test_a_corrupt_library_file_says_so(cache):
    user = dataclasses.replace(PendulumParams(), cart_mass=0.83)
    path = user_library_path(user)
    path.parent.mkdir(parents=True)
    path.write_bytes(b"not an npz")
    with pytest.raises(LibraryFileError, match="not a readable extremal library"):
        library_for(user)


def test_the_command_refuses_what_it_cannot_build(cache, capsys):
    assert main(["library", "--pendulum", "dip"]) == 2
    assert "has a shipped library" in capsys.readouterr().err
    assert main(["library", "--pendulum", "dip", "--jobs", "0"]) == 2
    assert main(["library", "--pendulum", "dip", "--tf-min", "3", "--tf-max", "2"]) == 2
    assert main(["library", "--pendulum", "no_such_pendulum.yaml", "--out", "x.npz"]) == 2


def test_a_library_built_from_what_solve_finds_is_used_by_solve(cache):
    """``dip-swingup library``'s default search: each time's first extremal is what solve
    finds (here the DIP's extremals carried over to the heavy DIP), then the continuation
    and the minimum check; afterwards solve starts from it."""
    from controllers.optimal.library_build import build_library
    from dip_env.model import load_pendulum

    heavy = load_pendulum(ROOT / "benchmarks" / "pendulums" / "heavy_dip.yaml")
    lib = build_library(heavy, grid=[2.9, 3.0], windings=[(1, -1)], log=False, search="solve")
    assert lib.metadata["search"] == "solve" and lib.tf.tolist() == [2.9, 3.0]
    assert lib.cost[1] <= lib.cost[0] * (1 + 1e-9)  # waiting is free: J* cannot rise
    assert lib.cost[1] <= 130.815  # at least what the transfer start alone finds at 3 s
    assert np.all(lib.direct_cost >= lib.cost * (1 - 1e-4))  # minima, not saddles
    lib.save(user_library_path(heavy))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        again = solve(3.0, heavy, winding=(1, -1))
    assert again.extra["start"] == "library"
    assert again.cost == pytest.approx(lib.cost[1], rel=1e-6)
    with pytest.raises(ValueError, match="search must be one of"):
        build_library(heavy, grid=[3.0], search="exhaustive")
