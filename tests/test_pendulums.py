"""Pendulum parameter files: the shipped ones, a round trip, and clear errors."""

from __future__ import annotations

import json
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest

import dip_env  # noqa: F401
from dip_env.model import (PendulumFileError, PendulumParams, load_pendulum, pendulum_names,
                           pendulum_record, resolve_pendulum, save_pendulum)
from dip_env.bench import (criteria_for, load_scenario, parameter_symbols, trial_scales,
                           validate_scenario, with_pendulum)
from dip_env.model.pendulums import params_from_mapping


def test_the_shipped_dip_is_the_papers_pendulum():
    assert {"dip", "tip"} <= set(pendulum_names())
    assert load_pendulum("dip") == PendulumParams()


def test_the_shipped_tip_has_jahn_et_al_links():
    tip = load_pendulum("tip")
    assert tip.n_links == 3
    assert tip.link_masses == (0.870, 0.928, 0.552)
    assert tip.joint_distances == (0.323, 0.418)
    env = gym.make("TIPSwingUp-v0")
    try:
        assert env.unwrapped.params == tip
        assert env.observation_space.shape == (11,)
    finally:
        env.close()


@pytest.mark.parametrize("suffix", [".yaml", ".json"])
def test_a_parameter_file_round_trips(tmp_path, suffix):
    params = PendulumParams.chain(3, cart_mass=1.3, cart_damping=0.2, force_limit=120.0)
    path = save_pendulum(params, tmp_path / f"rig{suffix}", name="rig")
    assert load_pendulum(path) == params
    env = gym.make("DIPSwingUp-v0", pendulum=str(path))
    try:
        assert env.unwrapped.nominal_params == params
    finally:
        env.close()


_FULL = PendulumParams().to_dict()


@pytest.mark.parametrize("content, message", [
    ({**_FULL, "cart_mass": -1.0}, "cart_mass must be positive"),
    ({**_FULL, "link_masses": [0.8, 0.5], "inertias": [0.01]}, "inertias must have 2 entries"),
    ({**_FULL, "cart_mas": 1.0}, "unknown keys \\['cart_mas'\\]"),
    ({**_FULL, "gravity": "strong"}, "gravity must be a number"),
    ({k: v for k, v in _FULL.items() if k != "inertias"}, "missing \\['inertias'\\]"),
    ({"cart_mass": 1.0}, "missing \\['link_masses', 'com_distances', 'joint_distances'"),
    ([1, 2], "must hold a mapping"),
])
def test_bad_files_say_what_is_wrong(tmp_path, content, message):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(content))
    with pytest.raises(PendulumFileError, match=message):
        load_pendulum(path)


def test_a_file_leaves_out_only_what_has_a_default_of_its_own(tmp_path):
    """The drawn lengths, the cart's damping and g; a single link needs no joint distances.
    A link's inertia or damping left out would be the paper's, for another pendulum."""
    rig = PendulumParams.chain(2, cart_mass=1.3, force_limit=50.0, cart_damping=0.3)
    record = {k: v for k, v in rig.to_dict().items()
              if k not in ("link_lengths", "cart_damping", "gravity")}
    assert params_from_mapping(record) == replace(rig, cart_damping=0.0)
    single = {k: v for k, v in PendulumParams.chain(1).to_dict().items() if k != "joint_distances"}
    assert params_from_mapping(single).n_links == 1
    for field in ("inertias", "joint_damping", "force_limit", "track_half_length"):
        with pytest.raises(PendulumFileError, match=f"missing \\['{field}'\\]"):
            resolve_pendulum({k: v for k, v in record.items() if k != field})


def test_unparsable_missing_and_unknown_pendulums(tmp_path):
    broken = tmp_path / "broken.yaml"
    broken.write_text("cart_mass: [1.0\n")
    with pytest.raises(PendulumFileError, match="cannot parse"):
        load_pendulum(broken)
    with pytest.raises(PendulumFileError, match="does not exist"):
        load_pendulum(tmp_path / "absent.yaml")
    with pytest.raises(PendulumFileError, match="unknown pendulum 'quad'"):
        load_pendulum("quad")
    with pytest.raises(ValueError, match="not both"):
        gym.make("DIPSwingUp-v0", pendulum="dip", params=PendulumParams())


def test_the_spread_draws_every_parameter_of_the_pendulum():
    # The DIP's order is the one its results were drawn in: it must not change.
    assert parameter_symbols(2) == ("M", "m1", "m2", "a1", "a2", "l1", "I1", "I2", "c1", "c2")
    tip = with_pendulum(load_scenario("realistic"), "tip")
    scales = trial_scales(tip, seed=0, trial=3)
    assert set(scales) == set(load_pendulum("tip").symbols()) == set(parameter_symbols(3))
    assert all(0.95 <= v <= 1.05 for v in scales.values())
    assert {f"param_{s}" for s in parameter_symbols(3)} <= set(criteria_for(3))


def test_a_scenario_names_its_pendulum_and_checks_its_symbols(tmp_path):
    sc = validate_scenario({"name": "tip", "pendulum": "tip", "param_scales": {"m3": 1.1}})
    assert sc["pendulum"]["name"] == "tip"
    assert validate_scenario(dict(sc)) == sc
    with pytest.raises(ValueError, match="unknown parameter 'm3'"):
        validate_scenario({"name": "dip", "param_scales": {"m3": 1.1}})
    with pytest.raises(ValueError, match="scenario key 'pendulum'"):
        validate_scenario({"name": "x", "pendulum": str(tmp_path / "none.yaml")})
    env_obs = gym.make("DIPSwingUp-v0", pendulum=sc["pendulum"]).reset(seed=0)[0]
    assert env_obs.shape == (11,) and np.all(np.isfinite(env_obs))


def test_a_pendulum_record_is_its_name_and_every_field(tmp_path, monkeypatch):
    """The portable form reads back to the same parameters where its file does not exist."""
    tip = load_pendulum("tip")
    monkeypatch.chdir(tmp_path)
    save_pendulum(tip, tmp_path / "rig.yaml", name="ignored label")
    records = {"tip": pendulum_record("tip"), "rig": pendulum_record("rig.yaml"),
               "mine": pendulum_record({"name": "mine", **tip.to_dict()}),
               "custom": pendulum_record(tip)}
    (tmp_path / "rig.yaml").unlink()
    for name, record in records.items():
        assert record == {"name": name, **tip.to_dict()}
        assert resolve_pendulum(json.loads(json.dumps(record))) == tip
    assert pendulum_record(None) == {"name": "dip", **PendulumParams().to_dict()}
    assert validate_scenario({"name": "x", "pendulum": "tip"})["pendulum"] == records["tip"]
    with pytest.raises(PendulumFileError, match="unknown pendulum 'quad'"):
        pendulum_record("quad")
