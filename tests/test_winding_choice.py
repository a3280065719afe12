"""The reference chosen for robustness (``winding: robust``) and the measure behind it."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.tracking.sensitivity import Imperfections, closed_loop_sensitivity
from dip_env.bench import load_scenario, validate_scenario
from dip_swingup.catalog import (_tvlqr_design, make_controller, reference_trajectory,
                                 resolve_winding, winding_choice)
from dip_env.bench.scenario import scenario_names
from dip_swingup.winding_choice import (SCREENING_LOOK, SCREENING_TRIALS, Candidate,
                                        WindingChoice, _two_proportion_z, choice_key,
                                        imperfections_of, recorded_choice, shipped_choices)


def _leaves(value, path=""):
    if isinstance(value, dict):
        return [leaf for k, v in value.items() for leaf in _leaves(v, f"{path}/{k}")]
    if isinstance(value, (list, tuple)):
        return [leaf for i, v in enumerate(value) for leaf in _leaves(v, f"{path}[{i}]")]
    return [(path, value)]


def assert_same_choice(recorded, made):
    """The same choice, candidates, trials, wins and reason; its figures (costs, spreads) to
    1e-6: the solver stops at its tolerance, and another CPU's arithmetic moves the last
    digits of a solution."""
    a, b = _leaves(recorded.to_dict()), _leaves(made.to_dict())
    assert [path for path, _ in a] == [path for path, _ in b]
    for (path, x), (_, y) in zip(a, b):
        if isinstance(x, float) and isinstance(y, float):
            assert x == pytest.approx(y, rel=1e-6, abs=1e-9), path
        else:
            assert x == y, path


@pytest.fixture(scope="module")
def dip_design():
    from dip_env.model import PendulumParams

    params = PendulumParams()
    return params, _tvlqr_design("optimal", 2.2, 0.005, params, (1, -1))


def test_the_measure_grows_with_every_imperfection_and_vanishes_without(dip_design):
    params, design = dip_design
    none = closed_loop_sensitivity(design, params, Imperfections())
    assert none.expected_cost == 0.0 and np.all(none.final_angle_std == 0.0)
    base = dict(param_spread=0.02, cart_friction=0.5, joint_friction=0.002,
                position_std=(1e-3, 2e-3), rate_std=(0.02, 0.02), force_std=0.5,
                start_half_width=0.01)
    reference = closed_loop_sensitivity(design, params, Imperfections(**base)).expected_cost
    assert reference > 0
    for key, value in base.items():
        larger = {**base, key: tuple(3 * v for v in value) if isinstance(value, tuple)
                  else 3 * value}
        assert closed_loop_sensitivity(design, params,
                                       Imperfections(**larger)).expected_cost > reference, key


def test_imperfections_are_checked_and_read_from_a_scenario():
    with pytest.raises(ValueError, match="param_spread"):
        Imperfections(param_spread=-0.1)
    with pytest.raises(ValueError, match="position_std"):
        Imperfections(position_std=(1e-3,))
    lab = imperfections_of(load_scenario("lab"))
    assert lab.param_spread == pytest.approx(0.05)          # the middle of 2-8%
    assert lab.cart_friction == pytest.approx(1.25)
    # differenced encoders: the noise of two positions over one 5 ms period
    assert lab.rate_std[1] == pytest.approx(np.sqrt(2) * lab.position_std[1] / 0.005)


def test_the_screening_test_is_one_sided_and_pooled():
    assert _two_proportion_z((25, 50), (4, 50)) > 4
    assert _two_proportion_z((4, 50), (25, 50)) < -4
    assert _two_proportion_z((50, 50), (50, 50)) == 0.0
    assert _two_proportion_z((0, 50), (0, 50)) == 0.0


def test_robust_is_a_winding_a_scenario_may_ask_for():
    assert validate_scenario({"winding": "robust"})["winding"] == "robust"
    with pytest.raises(ValueError, match="robust"):
        validate_scenario({"winding": "sturdy"})
    pinned = validate_scenario({"winding": [1, -1]})
    assert resolve_winding(pinned) is pinned


def test_robust_is_the_default():
    assert validate_scenario({})["winding"] == "robust"
    assert load_scenario("realistic")["winding"] == "robust"
    assert load_scenario("tip-realistic")["winding"] == "robust"


def test_on_the_dip_robust_keeps_the_cheapest_swing_up():
    """(1, 1) strays less under realistic's imperfections, but does not win more trials:
    the choice stays the cheapest, what "best" picks, and the screening stops at its first
    look."""
    scenario = load_scenario("realistic")
    choice = winding_choice(scenario, recorded=False)
    best = reference_trajectory("optimal", 2.2, None, "best")
    assert choice.winding == (1, -1)
    assert reference_trajectory("optimal", 2.2, None, choice.winding).cost == pytest.approx(
        best.cost)
    robust = min((c for c in choice.candidates if c.excluded is None),
                 key=lambda c: c.expected_cost)
    assert robust.winding == (1, 1) and robust.screened == (SCREENING_LOOK, SCREENING_LOOK)
    assert "did not win significantly" in choice.reason
    assert f"stopped after {SCREENING_LOOK} of {SCREENING_TRIALS} trials" in choice.reason
    assert_same_choice(winding_choice(scenario), choice)  # the shipped record is this one


def test_on_the_triple_the_default_picks_what_the_hand_pin_picked():
    """tip-realistic pinned (1, 1, -1) by hand; the default finds it without the pin."""
    scenario = load_scenario("tip-realistic")
    choice = winding_choice(scenario, recorded=False)
    assert choice.winding == (1, 1, -1)
    cheapest = min((c for c in choice.candidates if c.excluded is None), key=lambda c: c.cost)
    assert cheapest.winding == (1, 1, 1)
    robust = choice.candidates[[c.winding for c in choice.candidates].index((1, 1, -1))]
    assert robust.screened[0] > cheapest.screened[0]
    assert robust.screened[1] == SCREENING_TRIALS      # ahead at every look: not stopped
    assert "(+1, +1, -1) chosen for robustness" in choice.summary()
    assert_same_choice(winding_choice(scenario), choice)
    controller = make_controller("tvlqr", scenario)
    assert np.allclose(controller.trajectory.x[-1][1:4], np.pi * np.array([1, 1, -1]))


def test_every_shipped_scenario_has_its_choice_recorded():
    """A shipped scenario edited since its choice was recorded has another key: re-run
    benchmarks/reference_choices.py --write."""
    records = shipped_choices()
    for name in scenario_names():
        scenario = load_scenario(name)
        if scenario["winding"] == "robust":
            key = choice_key(scenario)
            assert key in records and records[key]["scenario"] == name, name
            assert recorded_choice(key) == WindingChoice.from_dict(records[key]["choice"])


def test_a_choice_round_trips_and_a_bad_record_is_refused():
    record = next(iter(shipped_choices().values()))["choice"]
    choice = WindingChoice.from_dict(record)
    assert WindingChoice.from_dict(choice.to_dict()) == choice
    with pytest.raises(ValueError, match="not a recorded winding choice"):
        WindingChoice.from_dict({"winding": [1, -1]})
    # A candidate held on the track says so, and keeps it through its record.
    held = WindingChoice((1, 1), "the cheapest swing-up also strays least", (
        Candidate((1, 1), 157.65, 6.7, 0.874, (0.035, 0.031), held_within=0.72),))
    assert WindingChoice.from_dict(held.to_dict()) == held
    assert "J 157.65 N^2 s (held within +-0.72 m of the track), expected" in held.summary()
    assert "held within" not in choice.summary()


def test_the_key_is_the_content_not_the_name():
    realistic = load_scenario("realistic")
    renamed = {**realistic, "name": "mine", "description": "", "winding": "best"}
    assert choice_key(renamed) == choice_key(realistic)
    assert choice_key({**realistic, "cart_friction": 3.0}) != choice_key(realistic)
    assert choice_key(realistic, trials=20) != choice_key(realistic)


def test_a_new_scenario_is_chosen_once_and_kept(tmp_path, monkeypatch):
    import dip_swingup.winding_choice as module

    monkeypatch.setattr(module, "user_choice_path", lambda key: tmp_path / f"{key}.json")
    # A scenario of no shipped record: nominal with less start noise.
    scenario = validate_scenario({**load_scenario("nominal"), "name": "quiet",
                                  "start_noise": 0.005})
    key = choice_key(scenario)
    assert recorded_choice(key) is None
    choice = winding_choice(scenario)
    assert (tmp_path / f"{key}.json").is_file() and recorded_choice(key) == choice
    (tmp_path / f"{key}.json").write_text("{not json")
    with pytest.warns(RuntimeWarning, match="unreadable recorded reference choice"):
        assert recorded_choice(key) is None


def test_the_commands_state_the_choice_and_track_it(capsys):
    from dip_swingup.cli import main

    assert main(["track", "--scenario", "realistic", "--controller", "tvlqr"]) == 0
    out = capsys.readouterr().out
    assert "reference winding (+1, -1) chosen for robustness: the cheapest" in out
    assert "(+1, +1): J 57.09 N^2 s, expected closed-loop cost" in out
    assert "SUCCESS" in out


def test_a_scenario_no_winding_can_swing_up_in_is_unavailable_in_one_line():
    from dip_swingup.catalog import ControllerUnavailable

    short = validate_scenario({**load_scenario("realistic"), "name": "short", "tf": 0.5})
    with pytest.raises(ControllerUnavailable, match="no winding has a swing-up on the track "
                                                    "at t_f = 0.5 s") as info:
        make_controller("tvlqr", short)
    assert "\n" not in str(info.value)


def test_the_candidates_share_one_time_budget():
    """The choice solves every winding's reference within one time limit, as "best" does."""
    from controllers.errors import SolverDidNotConverge
    from dip_swingup.catalog import _one_time_budget

    with _one_time_budget(0.0):
        with pytest.raises(SolverDidNotConverge, match="time limit of .* ran out"):
            reference_trajectory("optimal", 2.345, None, (1, 1))
