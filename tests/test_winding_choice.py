"""The reference chosen for robustness (``winding: robust``) and the measure behind it."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.tracking.sensitivity import Imperfections, closed_loop_sensitivity
from dip_env.bench import load_scenario, validate_scenario
from dip_swingup.catalog import (_tvlqr_design, make_controller, reference_trajectory,
                                 resolve_winding, winding_choice)
from dip_swingup.winding_choice import _two_proportion_z, imperfections_of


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


def test_on_the_dip_robust_keeps_the_cheapest_swing_up():
    """(1, 1) strays less under realistic's imperfections, but does not win significantly
    more trials: the choice stays the cheapest, what "best" picks."""
    scenario = validate_scenario({**load_scenario("realistic"), "winding": "robust"})
    choice = winding_choice(scenario)
    best = reference_trajectory("optimal", 2.2, None, "best")
    assert choice.winding == (1, -1)
    assert reference_trajectory("optimal", 2.2, None, choice.winding).cost == pytest.approx(
        best.cost)
    robust = min((c for c in choice.candidates if c.excluded is None),
                 key=lambda c: c.expected_cost)
    assert robust.winding == (1, 1) and robust.screened is not None
    assert "did not win significantly" in choice.reason


def test_on_the_triple_robust_picks_what_the_hand_pin_picks():
    """tip-realistic pins (1, 1, -1) by hand; without the pin the choice finds it."""
    pinned = load_scenario("tip-realistic")
    scenario = validate_scenario({**pinned, "winding": "robust"})
    choice = winding_choice(scenario)
    assert choice.winding == tuple(pinned["winding"]) == (1, 1, -1)
    cheapest = min((c for c in choice.candidates if c.excluded is None), key=lambda c: c.cost)
    assert cheapest.winding == (1, 1, 1)
    assert choice.candidates[[c.winding for c in choice.candidates].index((1, 1, -1))].screened[0] \
        > cheapest.screened[0]
    assert "(+1, +1, -1) chosen for robustness" in choice.summary()
    controller = make_controller("tvlqr", scenario)
    assert np.allclose(controller.trajectory.x[-1][1:4], np.pi * np.array([1, 1, -1]))


def test_the_commands_state_the_choice_and_track_it(capsys):
    from dip_swingup.cli import main

    assert main(["track", "--scenario", "realistic", "--winding", "robust",
                 "--controller", "tvlqr"]) == 0
    out = capsys.readouterr().out
    assert "reference winding (+1, -1) chosen for robustness: the cheapest" in out
    assert "(+1, +1): J 57.09 N^2 s, expected closed-loop cost" in out
    assert "SUCCESS" in out
