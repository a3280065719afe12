"""Settings derived by rule for a pendulum nobody tuned, and scenarios scaled to a pendulum."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from controllers.derived import per_link, scaling
from controllers.estimation.kalman import KalmanSettings
from controllers.optimal.swingup import SwingupSettings
from controllers.tracking.adaptive import AdaptiveSettings
from controllers.tracking.rig import RigSettings
from controllers.tracking.tvlqr import TVLQRSettings
from controllers.tuning import (load_settings, reference_pendulum, settings_with_origin,
                                tuned_values)
from dip_env.bench.scenario import load_scenario, scaled_scenario, validate_scenario
from dip_env.model import PendulumParams, load_pendulum, resolve_pendulum
from dip_env.model.scales import pendulum_scales

ROOT = Path(__file__).resolve().parents[1]
LIGHT = ROOT / "benchmarks" / "pendulums" / "light_dip.yaml"
SQRT2 = math.sqrt(2.0)


def _twice(p: PendulumParams) -> PendulumParams:
    """The pendulum twice the size: lengths and masses x 2, so inertias x 8, and the joint
    damping x 8 / sqrt(2) (N m s/rad: mass x length^2 / time, time x sqrt(2))."""
    return dataclasses.replace(
        p, cart_mass=2 * p.cart_mass, link_masses=[2 * m for m in p.link_masses],
        com_distances=[2 * a for a in p.com_distances],
        joint_distances=[2 * d for d in p.joint_distances],
        inertias=[8 * i for i in p.inertias],
        joint_damping=[8 / SQRT2 * c for c in p.joint_damping],
        link_lengths=[2 * d for d in p.link_lengths], track_half_length=2 * p.track_half_length)


@pytest.fixture(scope="module")
def dip():
    return load_pendulum("dip")


@pytest.fixture(scope="module")
def big(dip):
    return _twice(dip)


def test_a_pendulum_twice_the_size_has_the_scales_of_its_size(dip, big):
    s = scaling(big, dip)
    assert s.force == pytest.approx(2.0) and s.moment == pytest.approx(4.0)
    assert s.length == pytest.approx(2.0)
    assert s.rate == pytest.approx(1 / SQRT2, rel=1e-9) and s.time == pytest.approx(SQRT2)
    assert pendulum_scales(dip).time == pytest.approx(1 / pendulum_scales(dip).rate)


def test_the_tvlqr_rule_on_a_pendulum_twice_the_size(dip, big):
    tuned = TVLQRSettings.for_pendulum(dip)
    derived, origin = settings_with_origin(TVLQRSettings, big, "tvlqr")
    assert origin == "derived from dip's by rule (controllers/tuned/dip/tvlqr.yaml)"
    assert derived.e_x == pytest.approx(2 * tuned.e_x)
    assert derived.e_th == tuned.e_th
    assert derived.e_xd == pytest.approx(SQRT2 * tuned.e_xd)
    assert derived.e_thd == pytest.approx(tuned.e_thd / SQRT2)
    assert derived.u == pytest.approx(2 * tuned.u)
    assert derived.friction_robust_joint is None


def test_the_adaptive_rule_on_a_pendulum_twice_the_size(dip, big):
    tuned, derived = AdaptiveSettings.for_pendulum(dip), AdaptiveSettings.for_pendulum(big)
    assert derived.identify_at == pytest.approx(SQRT2 * tuned.identify_at)
    assert derived.replan_lead == pytest.approx(SQRT2 * tuned.replan_lead)
    assert derived.replan_interval is None
    assert derived.friction_smoothing == pytest.approx(SQRT2 * tuned.friction_smoothing)
    assert derived.coulomb_prior_std == pytest.approx(2 * tuned.coulomb_prior_std)


def test_the_rig_rule_on_a_pendulum_twice_the_size(dip, big):
    tuned = load_settings(RigSettings, dip, "rig")
    derived = load_settings(RigSettings, big, "rig")
    assert derived.replan.identify_at == pytest.approx([SQRT2 * t for t in (0.5, 1.1)])
    assert derived.replan.lead == pytest.approx(SQRT2 * tuned.replan.lead)
    assert derived.replan.push_duration == pytest.approx(SQRT2 * tuned.replan.push_duration)
    assert derived.replan.interval is tuned.replan.interval is None  # N's default mesh
    assert derived.replan.identification == pytest.approx(
        {"coulomb_prior_std": 4.0, "pulse_prior_std": 40.0})
    assert derived.dither.amplitude == pytest.approx(2 * tuned.dither.amplitude)
    assert derived.dither.period == tuned.dither.period
    assert derived.estimation.disturbance_std == pytest.approx(
        2 * tuned.estimation.disturbance_std / 2 ** 0.25)
    assert derived.estimation.accel_std == pytest.approx(tuned.estimation.accel_std / 2)
    est, est0 = derived.estimation, tuned.estimation
    assert est.initial_rate_variance == pytest.approx(est0.initial_rate_variance / 2)
    assert est.initial_disturbance_variance == pytest.approx(
        4 * est0.initial_disturbance_variance)
    assert est.initial_joint_accel_variance == pytest.approx(
        est0.initial_joint_accel_variance / 4)
    assert derived.balance.accel_std == pytest.approx(tuned.balance.accel_std / 2)
    assert derived.balance.delay_after == pytest.approx(SQRT2 * tuned.balance.delay_after)
    assert derived.balance.delay == tuned.balance.delay == "identified"
    ex, ex0 = derived.balance.excursions, tuned.balance.excursions
    assert ex["e_thd"] == pytest.approx([v / SQRT2 for v in ex0["e_thd"]])
    assert ex["u"] == pytest.approx(2 * ex0["u"]) and ex["e_th"] == ex0["e_th"]
    # Derived settings are fitted to the swing like tuned ones.
    assert RigSettings.for_pendulum(big, tf=1.6, dt=0.005).replan.identify_at == pytest.approx(
        [SQRT2 * 0.5])


def test_the_kalman_filter_rule_on_a_pendulum_twice_the_size(dip, big):
    """tvlqr-kf's filter: the DIP's accelerations and rate prior, at the natural frequency's
    square (the rig's filter's rule), where it was one number for every pendulum."""
    tuned, derived = KalmanSettings.for_pendulum(dip), KalmanSettings.for_pendulum(big)
    assert tuned == KalmanSettings()  # the DIP has no file of its own: the defaults
    assert derived.accel_std == pytest.approx(tuned.accel_std / 2)
    assert derived.initial_rate_variance == pytest.approx(tuned.initial_rate_variance / 2)
    with pytest.raises(ValueError, match="KalmanSettings.accel_std"):
        KalmanSettings(accel_std=float("nan"))


def test_the_shipped_pendulums_keep_their_own_files(dip):
    tip = load_pendulum("tip")
    for params, name, topics in ((dip, "dip", ("tvlqr", "adaptive", "rig", "swingup")),
                                 (tip, "tip", ("tvlqr", "adaptive"))):
        assert reference_pendulum(params) == (name, params)
        for topic in topics:
            tuned = tuned_values(params, topic)
            assert tuned.own and tuned.pendulum == name
    assert settings_with_origin(TVLQRSettings, dip, "tvlqr") == (
        TVLQRSettings(), "own file controllers/tuned/dip/tvlqr.yaml")
    assert settings_with_origin(RigSettings, tip, "rig") == (
        RigSettings(), "defaults (tip has no rig file)")
    assert TVLQRSettings.for_pendulum(tip) == TVLQRSettings(e_th=0.05, e_thd=5.0,
                                                            friction_robust_joint=3)


def test_the_light_dip_gets_derived_settings_and_says_so(dip):
    light = load_pendulum(LIGHT)
    tuned = tuned_values(light, "rig")
    assert not tuned.own and tuned.pendulum == "dip"
    settings, origin = settings_with_origin(RigSettings, light, "rig")
    assert origin.startswith("derived from dip's by rule")
    assert settings == load_settings(RigSettings, light, "rig")
    s = scaling(light, dip)
    assert s.force == pytest.approx((0.5 + 0.3) / (0.8 + 0.853 + 0.510))
    assert settings.dither.amplitude == pytest.approx(10.0 * s.force)
    assert settings.dither.amplitude < 4.0
    assert TVLQRSettings.for_pendulum(light).u == pytest.approx(2.2144 * s.force)
    assert TVLQRSettings.for_pendulum(light) != TVLQRSettings.for_pendulum(dip)
    # The solver's times follow the time scale; its counts stay.
    swingup, origin = settings_with_origin(SwingupSettings, light, "swingup")
    tuned = SwingupSettings.for_pendulum(dip)
    assert origin.startswith("derived from dip's by rule")
    assert swingup.delay_from_tf == pytest.approx(tuned.delay_from_tf * s.time)
    assert swingup.delay_from_tf < tuned.delay_from_tf  # the light DIP is faster
    assert swingup.library_intervals_per_second * swingup.delay_from_tf == pytest.approx(
        tuned.library_intervals_per_second * tuned.delay_from_tf)
    assert (swingup.library_newton_iterations, swingup.direct_fallback_intervals) == (
        tuned.library_newton_iterations, tuned.direct_fallback_intervals)


def test_a_four_link_pendulum_derives_from_the_triple():
    chain, tip = PendulumParams.chain(4), load_pendulum("tip")
    assert reference_pendulum(chain)[0] == "tip"
    assert reference_pendulum(PendulumParams.chain(1))[0] == "dip"
    derived = TVLQRSettings.for_pendulum(chain)
    assert derived.e_th == 0.05 and derived.friction_robust_joint == 4
    assert derived.e_thd == pytest.approx(5.0 * scaling(chain, tip).rate)
    # The dampings the balance is made robust over, in N m s/rad: a moment times a time.
    s = scaling(chain, tip)
    assert derived.friction_robust_scale == pytest.approx(s.moment * s.time)
    assert TVLQRSettings.for_pendulum(tip).friction_robust_scale == 1.0
    # The re-plan's work per node grows with the cube of the state dimension, 10 against 8.
    assert AdaptiveSettings.for_pendulum(chain).replan_interval == pytest.approx(
        0.02 * (5 / 4) ** 3)
    assert load_settings(RigSettings, chain, "rig").replan.interval is None
    assert settings_with_origin(RigSettings, chain, "rig")[1] == (
        "derived from tip's by rule (tip's defaults)")


def test_per_link_values_are_carried_from_the_top(dip):
    s4 = scaling(PendulumParams.chain(4), dip)
    assert per_link((0.25, 0.7), 2.0, s4) == (0.5, 0.5, 0.5, 1.4)
    s1 = scaling(PendulumParams.chain(1), dip)
    assert per_link((0.25, 0.7), 1.0, s1) == (0.7,)
    assert per_link(0.3, 2.0, s1) == 0.6


def test_a_scenario_scaled_to_a_pendulum_twice_the_size(dip, big):
    lab = load_scenario("lab")
    scaled = scaled_scenario(lab, big, "lab-big")
    assert scaled["name"] == "lab-big"
    assert scaled["cart_friction"] == pytest.approx([2 * v for v in lab["cart_friction"]])
    assert scaled["pulse_force"] == pytest.approx([2 * v for v in lab["pulse_force"]])
    assert scaled["action_noise"] == pytest.approx([2 * v for v in lab["action_noise"]])
    assert scaled["joint_friction"] == pytest.approx([4 * v for v in lab["joint_friction"]])
    assert scaled["extra_cart_damping"] == pytest.approx(
        [2 / (2 / SQRT2) * v for v in lab["extra_cart_damping"]])
    assert scaled["quantization"][0] == pytest.approx([2 * v for v in lab["quantization"][0]])
    assert scaled["quantization"][1] == lab["quantization"][1]
    assert scaled["pulse_duration"] == pytest.approx(SQRT2 * lab["pulse_duration"])
    # Twice the size is sqrt(2) times slower: as still in its own time, its rates are lower.
    assert lab["rate_tolerance"] == 1.0
    assert scaled["rate_tolerance"] == pytest.approx(1.0 / SQRT2)
    for key in ("tf", "delay", "force_lag", "control_period", "param_spread", "pulse_window"):
        assert scaled[key] == lab[key]
    assert resolve_pendulum(scaled["pendulum"]) == big
    realistic = load_scenario("realistic")
    rates = scaled_scenario(realistic, big)["velocity_noise"]
    assert rates == pytest.approx([0.02 * SQRT2, 0.02 / SQRT2])


def test_a_scenario_scaled_to_its_own_pendulum_is_unchanged(dip):
    lab = load_scenario("lab")
    same = scaled_scenario(lab, "dip", "lab")
    assert {k: v for k, v in same.items() if k != "description"} == {
        k: v for k, v in lab.items() if k != "description"}


def test_another_pendulum_meets_the_scenario_scaled_unless_asked_as_written(dip, big):
    from dip_env.bench import with_pendulum

    lab = load_scenario("lab")
    scaled = with_pendulum(lab, big, scaled=True)
    assert scaled == scaled_scenario(lab, big)
    assert scaled["name"] == "lab-scaled"
    written = with_pendulum(lab, big)
    assert written["cart_friction"] == lab["cart_friction"] and written["name"] == "lab"
    # Nothing to carry to the scenario's own pendulum; a scenario without imperfections
    # carries only its success criterion's rate tolerance.
    assert with_pendulum(lab, "dip", scaled=True) == lab
    nominal = load_scenario("nominal")
    carried, written = with_pendulum(nominal, big, scaled=True), with_pendulum(nominal, big)
    assert carried["rate_tolerance"] == pytest.approx(1.0 / SQRT2)
    same = ("name", "description", "rate_tolerance")
    assert ({k: v for k, v in carried.items() if k not in same}
            == {k: v for k, v in written.items() if k not in same})


def test_a_sweep_carries_its_disturbance_levels_to_the_pendulum(dip, big):
    from dip_env.bench import criterion_scenarios, with_pendulum
    from dip_env.bench.criteria import levels_carried

    base = with_pendulum(load_scenario("nominal"), big, scaled=True)
    assert levels_carried(base) and not levels_carried(base, scaled=False)
    assert not levels_carried(load_scenario("nominal"))
    carried = criterion_scenarios("cart_friction", base)
    assert [lvl for lvl, _ in carried] == [lvl for lvl, _ in criterion_scenarios("cart_friction")]
    assert [sc["cart_friction"] for _, sc in carried] == pytest.approx(
        [2 * lvl for lvl, _ in carried])
    assert [sc["joint_friction"] for _, sc in criterion_scenarios("joint_friction", base)] == \
        pytest.approx([4 * lvl for lvl, _ in criterion_scenarios("joint_friction")])
    assert [sc["delay"] for _, sc in criterion_scenarios("delay", base)] == \
        [lvl for lvl, _ in criterion_scenarios("delay")]
    written = criterion_scenarios("cart_friction", base, scaled=False)
    assert [sc["cart_friction"] for _, sc in written] == [lvl for lvl, _ in written]
    params = criterion_scenarios("param_M", base)
    assert [sc["param_scales"]["M"] for _, sc in params] == [lvl for lvl, _ in params]


@pytest.mark.parametrize("command", ["track", "robustness", "eval-rl"])
def test_the_commands_scale_a_scenario_to_their_pendulum_by_default(command):
    from dip_swingup.cli import build_parser
    from dip_swingup.cli._common import with_options

    parse = build_parser().parse_args
    scaled = parse([command, "--pendulum", str(LIGHT)])
    written = parse([command, "--pendulum", str(LIGHT), "--imperfections", "as-written"])
    assert scaled.imperfections == "scaled" and written.imperfections == "as-written"
    realistic = load_scenario("realistic")
    for args in (scaled, written):
        args.winding = None  # eval-rl takes no winding
    assert with_options(realistic, scaled) == scaled_scenario(realistic, LIGHT)
    assert with_options(realistic, scaled)["cart_friction"] != realistic["cart_friction"]
    assert with_options(realistic, written)["cart_friction"] == realistic["cart_friction"]
    with pytest.raises(SystemExit):
        parse([command, "--imperfections", "halved"])


def test_success_holds_the_rates_to_the_scenarios_tolerance():
    """A balance whose link rate peaks at 1.2 rad/s fails the DIP's 1 rad/s and passes a
    scenario carried to a pendulum fast enough to allow 1.5; a tolerance must be positive."""
    from dip_env.bench.rollout import score_trial

    states = np.zeros((400, 6))
    states[:, 1:3] = [np.pi, -np.pi]
    states[200, 4] = 1.2
    kwargs = dict(terminated=False, steps=400, window=300, dt=0.005, track=1.0)
    assert not score_trial(states, [0.0] * 400, **kwargs).success
    assert score_trial(states, [0.0] * 400, rate_tolerance=1.5, **kwargs).success
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="'rate_tolerance' must be a positive number"):
            validate_scenario({"rate_tolerance": bad})
