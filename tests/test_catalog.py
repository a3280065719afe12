"""The controller catalog: its registry, a user's controllers by name and by entry point,
the errors, the cached references, and the tuned settings each pendulum gets."""

import importlib.metadata
import json
import textwrap
from dataclasses import replace

import numpy as np
import pytest

from controllers.derived import scaling
from controllers.optimal.swingup import SwingupSettings
from controllers.tracking.adaptive import AdaptiveSettings
from controllers.tracking.tvlqr import TVLQRSettings
from controllers.tuning import tuned_values
from dip_env.bench import load_scenario
from dip_env.model import PendulumParams, load_pendulum
from dip_swingup import catalog
from dip_swingup.catalog import (CONTROLLER_NAMES, CONTROLLERS, ControllerUnavailable,
                                 controller_info, controller_reference, make_controller,
                                 reference_trajectory)
from dip_swingup.cli import main

USER_MODULE = '''
"""Controllers of a user's own, for the catalog's tests."""


class Zero:
    """Pushes nothing: the pendulum stays hanging."""

    def __init__(self, scenario):
        self.scenario = scenario

    def reset(self):
        pass

    def act(self, t, observation):
        return 0.0


def tracked(scenario):
    """The catalog's tvlqr, built by a factory function."""
    from dip_swingup.catalog import make_controller

    return make_controller("tvlqr", scenario)


class NoAct:
    """Not a controller: it cannot act."""

    def reset(self):
        pass


def not_a_controller(scenario):
    return 42


def needs_a_package(scenario):
    import a_package_nobody_installed  # noqa: F401


NUMBER = 3
'''


@pytest.fixture
def user_module(tmp_path, monkeypatch):
    """An importable module ``user_controllers`` of a user's controllers."""
    (tmp_path / "user_controllers.py").write_text(textwrap.dedent(USER_MODULE))
    (tmp_path / "broken_controllers.py").write_text("raise RuntimeError('no rig attached')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    return "user_controllers"


def test_the_catalog_keeps_its_order_and_what_each_reads():
    assert CONTROLLER_NAMES == ("tvlqr", "tvlqr-initial", "tvlqr-kf", "tvlqr-adaptive",
                                "tvlqr-rig", "feedforward", "tvlqr-inversion", "rl", "rl-lab")
    info = {c.name: c for c in CONTROLLERS}
    assert info["feedforward"].reads == () and info["tvlqr-kf"].reads == ("encoders",)
    assert info["rl"].extra == "rl" and all(c.source == "catalog" for c in CONTROLLERS)
    assert controller_info("tvlqr") is info["tvlqr"]
    with pytest.raises(ValueError, match="already registered"):
        catalog.register("tvlqr", summary="again")(lambda scenario: None)


def test_a_user_class_by_module_and_attribute_runs_in_the_benchmark(user_module, tmp_path,
                                                                    capsys):
    out = tmp_path / "run.json"
    assert main(["robustness", "--scenario", "nominal", "--trials", "2", "--jobs", "1",
                 "--controllers", f"{user_module}:Zero,{user_module}:tracked",
                 "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["controllers"]
    assert rows[f"{user_module}:Zero"]["trials"] == 2
    assert rows[f"{user_module}:Zero"]["successes"] == 0
    assert rows[f"{user_module}:tracked"]["successes"] == 2
    capsys.readouterr()
    info = controller_info(f"{user_module}:Zero")
    assert info.summary == "Pushes nothing: the pendulum stays hanging."
    assert info.reads is None and info.source == "module:attribute"
    assert controller_reference(f"{user_module}:Zero", load_scenario("nominal")) is None
    # The constructor gets the validated (nominal) scenario.
    assert make_controller(f"{user_module}:Zero", load_scenario("lab")).scenario["name"] == "lab"


def test_track_accepts_a_user_controller(user_module, capsys):
    assert main(["track", "--scenario", "nominal", "--controller", f"{user_module}:tracked"]) == 0
    assert "SUCCESS" in capsys.readouterr().out


class _EntryPoint:
    """What importlib.metadata.entry_points gives, enough for the catalog."""

    def __init__(self, name, value):
        self.name, self.value, self.group = name, value, catalog.ENTRY_POINT_GROUP

    def load(self):
        return catalog._import_attribute(self.value)


@pytest.fixture
def entry_points(user_module, monkeypatch):
    points = [_EntryPoint("zero", f"{user_module}:Zero"),
              _EntryPoint("broken", "broken_controllers:Anything"),
              _EntryPoint("tvlqr", f"{user_module}:Zero")]  # shadowed by the catalog's

    def fake(**selection):
        group = selection.get("group")
        return [ep for ep in points if group in (None, ep.group)]

    monkeypatch.setattr(importlib.metadata, "entry_points", fake)
    return points


def test_an_entry_point_controller_is_listed_and_built(entry_points, capsys):
    assert catalog.controller_names() == CONTROLLER_NAMES + ("broken", "zero")
    assert make_controller("zero", load_scenario("nominal")).act(0.0, None) == 0.0
    assert controller_info("zero").source == "entry point"
    assert make_controller("tvlqr", load_scenario("nominal")).__class__.__name__ == \
        "TVLQRController"
    assert main(["controllers", "--json"]) == 0
    listed = {c["name"]: c for c in json.loads(capsys.readouterr().out)}
    assert listed["zero"]["summary"] == "Pushes nothing: the pendulum stays hanging."
    assert "no rig attached" in listed["broken"]["summary"]
    assert main(["controllers"]) == 0
    assert "zero: Pushes nothing" in capsys.readouterr().out
    with pytest.raises(ValueError, match="entry point 'broken'.*does not load.*no rig attached"):
        make_controller("broken", load_scenario("nominal"))


@pytest.mark.parametrize("name, message", [
    ("pid", r"unknown controller 'pid'; known: tvlqr, tvlqr-initial, .*rl-lab"),
    ("no_such_module_here:Thing", r"module 'no_such_module_here' does not import"),
    ("broken_controllers:Thing", r"does not import \(RuntimeError: no rig attached\)"),
    ("user_controllers:Missing", r"module 'user_controllers' has no attribute 'Missing'"),
    ("user_controllers:NoAct", r"class without act\(\).*does not follow"),
    ("user_controllers:NUMBER", r"is a int, neither a Controller class nor a factory"),
    ("user_controllers:not_a_controller", r"built a int, which does not follow"),
    (":Zero", r"named module:attribute"),
])
def test_names_that_are_not_controllers_say_why(user_module, name, message):
    with pytest.raises(ValueError, match=message) as caught:
        make_controller(name, load_scenario("nominal"))
    assert not isinstance(caught.value, ControllerUnavailable)


def test_robustness_refuses_a_user_module_that_does_not_import(user_module, capsys):
    assert main(["robustness", "--scenario", "nominal", "--trials", "1", "--jobs", "1",
                 "--controllers", "broken_controllers:Thing"]) == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]  # after any progress bar
    assert last.startswith("dip-swingup robustness: ") and "no rig attached" in last


def test_an_inversion_reference_that_does_not_converge_is_unavailable():
    # Graichen's inversion BVP of the triple has no solution at tip-realistic's 3.0 s.
    with pytest.raises(ControllerUnavailable, match=r"tvlqr-inversion cannot be built for "
                       r"scenario 'tip-realistic': no swing-up found at t_f = 3 s") as caught:
        make_controller("tvlqr-inversion", load_scenario("tip-realistic"))
    assert "\n" not in str(caught.value)


def test_a_missing_extra_is_unavailable_and_says_what_to_install(monkeypatch):
    def no_torch(scenario):
        raise ImportError("No module named 'torch'")

    entry = catalog._CATALOG["rl"]
    monkeypatch.setitem(catalog._CATALOG, "rl", replace(entry, factory=no_torch))
    with pytest.raises(ControllerUnavailable, match=r"install the 'rl' extra: pip install "
                                                    r"\"\.\[rl\]\""):
        make_controller("rl", load_scenario("nominal"))


def test_a_user_controller_missing_a_package_is_unavailable(user_module):
    with pytest.raises(ControllerUnavailable, match="a package it needs is missing"):
        make_controller(f"{user_module}:needs_a_package", load_scenario("nominal"))


def test_the_cached_reference_cannot_be_corrupted_by_a_caller(nominal):
    first = reference_trajectory("optimal", nominal["tf"], winding="paper")
    cost, x = first.cost, first.x.copy()
    first.extra["winding"] = "spoiled"
    first.x[:] = 0.0
    again = reference_trajectory("optimal", nominal["tf"], winding="paper")
    assert again.extra["winding"] == [1, 1] and again.cost == cost
    np.testing.assert_array_equal(again.x, x)
    controller = make_controller("tvlqr", nominal)
    np.testing.assert_array_equal(controller.trajectory.x, x)


# --- tuned settings -------------------------------------------------------------------------
def test_the_dip_and_the_triple_get_their_own_files():
    dip, tip = PendulumParams(), load_pendulum("tip")
    for topic in ("tvlqr", "adaptive", "swingup"):
        tuned = tuned_values(dip, topic)
        assert tuned.pendulum == "dip" and tuned.own and tuned.tuned_on and tuned.command
    for topic in ("tvlqr", "adaptive"):
        tuned = tuned_values(tip, topic)
        assert tuned.pendulum == "tip" and tuned.own
    assert TVLQRSettings.for_pendulum(dip) == TVLQRSettings()
    assert TVLQRSettings.for_pendulum(tip) == TVLQRSettings(e_th=0.05, e_thd=5.0,
                                                            friction_robust_joint=3)
    assert AdaptiveSettings.for_pendulum(dip) == AdaptiveSettings()
    assert AdaptiveSettings.for_pendulum(tip).replan_interval == 0.02
    assert SwingupSettings.for_pendulum(tip) == SwingupSettings.for_pendulum(dip)


def test_a_modified_dip_derives_from_the_dips_files_and_a_four_link_chain_from_the_triples():
    modified = PendulumParams().scaled(m1=1.1)
    tuned = tuned_values(modified, "tvlqr")
    assert tuned.pendulum == "dip" and not tuned.own
    derived = TVLQRSettings.for_pendulum(modified)
    assert derived.e_th == TVLQRSettings().e_th and derived.u > TVLQRSettings().u
    swingup, dip_swingup = (SwingupSettings.for_pendulum(modified),
                            SwingupSettings.for_pendulum(PendulumParams()))
    assert swingup.library_newton_iterations == dip_swingup.library_newton_iterations
    assert swingup.delay_from_tf == pytest.approx(
        dip_swingup.delay_from_tf * scaling(modified, PendulumParams()).time)
    chain = PendulumParams.chain(4)
    assert all(tuned_values(chain, topic).pendulum == "tip" for topic in ("tvlqr", "adaptive"))
    assert tuned_values(chain, "swingup") is None
    assert TVLQRSettings.for_pendulum(chain).e_th == 0.05
    assert AdaptiveSettings.for_pendulum(chain).replan_interval != AdaptiveSettings().replan_interval
    # The triple has no swing-up file: the defaults, scaled to the chain's time.
    assert SwingupSettings.for_pendulum(chain) == SwingupSettings.derived(
        chain, load_pendulum("tip"), SwingupSettings())


@pytest.mark.parametrize("cls, field, bad", [
    (TVLQRSettings, "e_x", 0.0), (TVLQRSettings, "e_th", (0.1, -0.1)),
    (TVLQRSettings, "u", float("inf")), (TVLQRSettings, "e_thd", "fast"),
    (TVLQRSettings, "friction_robust_joint", 0), (TVLQRSettings, "friction_robust_joint", 2.5),
    (SwingupSettings, "delay_from_tf", -1.0), (SwingupSettings, "library_newton_iterations", 0),
    (SwingupSettings, "direct_fallback_intervals", 200.5),
    (SwingupSettings, "library_intervals_per_second", True),
])
def test_settings_name_the_field_they_refuse(cls, field, bad):
    with pytest.raises(ValueError, match=rf"{cls.__name__}\.{field} must be"):
        cls(**{field: bad})


def test_per_link_excursions_and_the_weights():
    settings = TVLQRSettings(e_th=[0.1, 0.2])
    assert settings.e_th == (0.1, 0.2)
    Q, R = settings.weights(2)
    np.testing.assert_allclose(np.diag(Q)[1:3], [100.0, 25.0])
    assert R == pytest.approx(1 / 2.2144 ** 2)
