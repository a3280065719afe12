"""The rig controller's settings: checked fields, the tuned file each pendulum gets, the ablation."""

import dataclasses
import importlib.util
from pathlib import Path

import pytest

from controllers.tracking.rig import (BalanceSettings, DitherSettings, EstimationSettings,
                                      FrictionSettings, ReplanSettings, RigSettings)
from controllers.tuning import SettingsError, settings_from_mapping, tuned_values
from dip_env.model import PendulumParams, resolve_pendulum

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("cls, changes, field", [
    (ReplanSettings, {"lead": -0.1}, "ReplanSettings.lead"),
    (ReplanSettings, {"lead": float("nan")}, "ReplanSettings.lead"),
    (ReplanSettings, {"identify_at": (1.1, 0.5)}, "ReplanSettings.identify_at must be increasing"),
    (ReplanSettings, {"identify_at": ()}, "ReplanSettings.identify_at"),
    (ReplanSettings, {"identify_at": (0.5, -1.0)}, "ReplanSettings.identify_at"),
    (ReplanSettings, {"push_duration": 0.0}, "ReplanSettings.push_duration"),
    (ReplanSettings, {"push_duration": float("nan")}, "ReplanSettings.push_duration"),
    (ReplanSettings, {"smoother": "kalman"}, "ReplanSettings.smoother"),
    (ReplanSettings, {"cart_limit": -0.5}, "ReplanSettings.cart_limit"),
    (ReplanSettings, {"interval": 0.0}, "ReplanSettings.interval"),
    (ReplanSettings, {"interval": float("inf")}, "ReplanSettings.interval"),
    (ReplanSettings, {"identification": {"pulse_duration": 0.1}}, "ReplanSettings.identification"),
    (EstimationSettings, {"filter": False}, "EstimationSettings.disturbance_compensation"),
    (EstimationSettings, {"disturbance_std": -1.0}, "EstimationSettings.disturbance_std"),
    (EstimationSettings, {"accel_std": float("inf")}, "EstimationSettings.accel_std"),
    (EstimationSettings, {"initial_disturbance_variance": -4.0},
     "EstimationSettings.initial_disturbance_variance"),
    (FrictionSettings, {"smoothing": 0.0}, "FrictionSettings.smoothing"),
    (FrictionSettings, {"compensation": "yes"}, "FrictionSettings.compensation"),
    (BalanceSettings, {"friction": 1.0}, "BalanceSettings.friction needs"),
    (BalanceSettings, {"delay": 1}, "BalanceSettings.delay needs"),
    (BalanceSettings, {"actuator": True, "delay": "measured"}, "BalanceSettings.delay"),
    (BalanceSettings, {"actuator": True, "delay": -1}, "BalanceSettings.delay"),
    (BalanceSettings, {"actuator": True, "delay": 1.5}, "BalanceSettings.delay"),
    (BalanceSettings, {"actuator": True, "delay": True}, "BalanceSettings.delay"),
    (BalanceSettings, {"delay_after": -0.1}, "BalanceSettings.delay_after"),
    (BalanceSettings, {"delay_mismatch": 0}, "BalanceSettings.delay_mismatch"),
    (BalanceSettings, {"excursions": {"e_x": 0.4}}, "BalanceSettings.excursions"),
    (BalanceSettings, {"excursions": {"e_x": 0.4, "e_th": 0.1, "e_xd": 0.2, "e_thd": (0.2, -1),
                                      "u": 2.0}}, "BalanceSettings.excursions.e_thd"),
    (DitherSettings, {"amplitude": float("nan")}, "DitherSettings.amplitude"),
    (DitherSettings, {"amplitude": -1.0}, "DitherSettings.amplitude"),
    (DitherSettings, {"period": 3}, "DitherSettings.period must be an even"),
    (DitherSettings, {"period": 0}, "DitherSettings.period must be an even"),
])
def test_bad_settings_are_refused_naming_the_field(cls, changes, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        cls(**changes)


def test_a_settings_mapping_with_an_unknown_key_is_refused_with_the_known_ones():
    with pytest.raises(SettingsError, match=r"RigSettings\.dither: unknown .*'amplitude'"):
        settings_from_mapping(RigSettings, {"dither": {"amplitud": 8.0}})
    with pytest.raises(SettingsError, match="unknown RigSettings keys"):
        settings_from_mapping(RigSettings, {"diter": {}})
    with pytest.raises(ValueError, match="unknown keys"):
        RigSettings().replaced({"dither": {"amplitud": 8.0}})


def test_the_dip_gets_its_tuned_file_and_says_so():
    dip = resolve_pendulum("dip")
    tuned = tuned_values(dip, "rig")
    assert tuned.own and tuned.pendulum == "dip" and tuned.tuned_on and tuned.command
    assert "dither" in tuned.why
    s = RigSettings.for_pendulum(dip, tf=2.2, dt=0.005)
    # The values the DIP was tuned to (formerly RIG_IDENTIFY_AT and RIG_BALANCE for N = 2).
    assert s.replan.identify_at == (0.5, 1.1)
    assert s.balance == BalanceSettings(
        actuator=True, filter_lag=True, accel_std=5.0, delay="identified",
        excursions={"e_x": 0.4311, "e_th": 0.1488, "e_xd": 0.2307, "e_thd": (0.25, 0.7),
                    "u": 2.2144})
    assert s.dither == DitherSettings(amplitude=10.0)
    assert dataclasses.replace(s, replan=ReplanSettings(), balance=BalanceSettings(),
                               dither=DitherSettings()) == RigSettings()


def test_another_two_link_pendulum_gets_settings_derived_from_the_dips():
    other = dataclasses.replace(resolve_pendulum("dip"), cart_mass=1.3)
    tuned = tuned_values(other, "rig")
    assert not tuned.own and tuned.pendulum == "dip"
    derived = RigSettings.for_pendulum(other, tf=2.2, dt=0.005)
    dip = RigSettings.for_pendulum(resolve_pendulum("dip"), tf=2.2, dt=0.005)
    # A heavier cart: a stronger dither (tests/test_derived_settings.py has the rules).
    assert derived.dither.amplitude > dip.dither.amplitude
    assert derived.balance.delay == dip.balance.delay and derived.lag_model


@pytest.mark.parametrize("params", [PendulumParams.chain(4), resolve_pendulum("tip")],
                         ids=["chain4", "tip"])
def test_a_pendulum_whose_reference_has_no_rig_file_gets_the_defaults(params):
    assert tuned_values(params, "rig") is None
    settings = RigSettings.for_pendulum(params, tf=3.0, dt=0.005)
    if params == resolve_pendulum("tip"):
        assert settings == RigSettings()
    else:  # the triple's defaults, their times and forces scaled to the four-link chain
        assert settings.dither == RigSettings().dither and not settings.balance.actuator


def _ablation():
    spec = importlib.util.spec_from_file_location("ablate_rig", ROOT / "benchmarks" / "ablate_rig.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _flat(settings, prefix=""):
    out = {}
    for f in dataclasses.fields(settings):
        value = getattr(settings, f.name)
        if dataclasses.is_dataclass(value):
            out.update(_flat(value, f"{f.name}."))
        else:
            out[prefix + f.name] = value
    return out


def _changed(changes, prefix=""):
    out = set()
    for key, value in changes.items():
        if isinstance(value, dict) and key in ("replan", "estimation", "friction", "balance",
                                               "dither"):
            out |= _changed(value, f"{key}.")
        else:
            out.add(prefix + key)
    return out


def test_each_ablation_variant_differs_from_the_shipped_settings_only_in_its_levers():
    ablation = _ablation()
    shipped = RigSettings.for_pendulum(resolve_pendulum("dip"), tf=2.2, dt=0.005)
    base = _flat(shipped)
    variants = [(name, changes) for name, (controller, changes) in ablation.VARIANTS.items()
                if controller == "tvlqr-rig" and changes]
    assert len(variants) > 20
    for name, changes in variants:
        variant = _flat(shipped.replaced(changes))
        differ = {key for key in base if variant[key] != base[key]}
        assert differ == _changed(changes), name
