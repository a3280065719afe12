"""The robustness benchmark's bookkeeping: scenarios, seeding, intervals, the CLI."""

import json
import math

import numpy as np
import pytest

from dip_swingup.catalog import make_controller
from dip_env.robustness import (CRITERIA, criterion_scenarios, env_kwargs, load_scenario,
                                run_trial, scenario_names, trial_scales, validate_scenario,
                                wilson_interval)


def test_shipped_scenarios_load():
    assert {"nominal", "realistic", "hard"} <= set(scenario_names())
    real = load_scenario("realistic")
    assert real["param_spread"] == 0.05 and real["delay"] == 0.005
    assert load_scenario("hard")["param_spread"] == 0.10


def test_scenario_files_json_and_yaml(tmp_path):
    (tmp_path / "a.json").write_text(json.dumps({"name": "a", "cart_friction": 2.0}))
    (tmp_path / "b.yaml").write_text("name: b\ndelay: 0.01\n")
    assert load_scenario(tmp_path / "a.json")["cart_friction"] == 2.0
    assert load_scenario(str(tmp_path / "b.yaml"))["delay"] == 0.01
    (tmp_path / "c.json").write_text("{not json")
    with pytest.raises(ValueError, match="cannot parse"):
        load_scenario(tmp_path / "c.json")


@pytest.mark.parametrize("bad, match", [
    ({"name": "x", "frobnicate": 1}, "unknown scenario keys"),
    ({"name": "x", "cart_friction": -1}, "non-negative"),
    ({"name": "x", "delay": 0.003}, "whole number of control periods"),
    ({"name": "x", "param_scales": {"m9": 1.1}}, "unknown parameter"),
    ({"name": "x", "position_noise": [1, 2, 3]}, "position_noise"),
    ({"name": "x", "tf": 0}, "positive"),
])
def test_bad_scenarios_are_rejected(bad, match):
    with pytest.raises(ValueError, match=match):
        validate_scenario(bad)


def test_unknown_scenario_name_lists_the_known_ones():
    with pytest.raises(ValueError, match="nominal"):
        load_scenario("no-such-scenario")


def test_wilson_interval_known_values():
    # Closed form of the score interval, checked at the boundaries and the centre.
    low, high = wilson_interval(0, 10)
    assert low == 0.0 and high == pytest.approx(0.2775, abs=1e-4)
    low, high = wilson_interval(5, 10)
    assert (low + high) / 2 == pytest.approx(0.5) and high - low < 0.6
    low, high = wilson_interval(200, 200)
    assert high == 1.0 and low == pytest.approx(1 - 3.8415 / (200 + 3.8415), rel=1e-4)


def test_trial_scales_are_seeded_and_within_spread():
    sc = validate_scenario({"name": "s", "param_spread": 0.05})
    a, b = trial_scales(sc, 0, 3), trial_scales(sc, 0, 3)
    assert a == b and a != trial_scales(sc, 0, 4)
    assert all(0.95 <= v <= 1.05 for v in a.values()) and len(a) == 10


def test_env_kwargs_realise_the_scenario():
    kw = env_kwargs(load_scenario("realistic"), {"m1": 1.02})
    assert kw["action_delay"] == 1 and kw["cart_friction"] == 1.0
    assert kw["obs_noise"] == [0.001, 0.002, 0.002, 0.02, 0.02, 0.02]


def test_criteria_sweep_from_zero_to_beyond():
    for name, (_, levels) in CRITERIA.items():
        assert len(levels) >= 5, name
    pairs = criterion_scenarios("param_m1")
    assert [sc["param_scales"]["m1"] for _, sc in pairs] == CRITERIA["param_m1"][1]
    with pytest.raises(ValueError, match="unknown criterion"):
        criterion_scenarios("gravity")


def test_same_seed_same_trial_with_noise():
    sc = load_scenario("realistic")
    ctrl = make_controller("tvlqr", sc)
    rec1, rec2 = [], []
    r1 = run_trial(ctrl, sc, seed=7, trial=2, record=rec1)
    r2 = run_trial(ctrl, sc, seed=7, trial=2, record=rec2)
    assert r1 == r2
    assert np.array_equal(np.array([r[1] for r in rec1]), np.array([r[1] for r in rec2]))


def test_pulse_pushes_the_cart():
    sc = validate_scenario({"name": "p", "pulse_force": 40.0, "pulse_duration": 0.1,
                            "pulse_window": [0.5, 0.5]})
    quiet = validate_scenario({"name": "q"})
    ctrl = make_controller("tvlqr", quiet)
    rec_p, rec_q = [], []
    run_trial(ctrl, sc, 0, 0, record=rec_p)
    run_trial(ctrl, quiet, 0, 0, record=rec_q)
    steps = min(len(rec_p), len(rec_q))
    xp = np.array([r[1][0] for r in rec_p[:steps]])
    xq = np.array([r[1][0] for r in rec_q[:steps]])
    t = np.array([r[0] for r in rec_p[:steps]])
    assert np.abs(xp[t <= 0.5] - xq[t <= 0.5]).max() < 1e-12
    assert np.abs(xp[t > 0.7] - xq[t > 0.7]).max() > 1e-3


def test_robustness_cli_scenario_json(tmp_path):
    from dip_swingup.cli import main

    out = tmp_path / "r.json"
    assert main(["robustness", "--scenario", "realistic", "--trials", "3",
                 "--controllers", "tvlqr,feedforward", "--jobs", "1", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["scenario"] == "realistic"
    for name in ("tvlqr", "feedforward"):
        st = data["controllers"][name]
        assert st["trials"] == 3 and 0 <= st["successes"] <= 3
        assert st["ci_low"] <= st["success_rate"] <= st["ci_high"]
        assert math.isfinite(st["J_mean"])
    assert data["controllers"]["feedforward"]["successes"] == 0


def test_robustness_cli_rejects_unknown_controller(capsys):
    from dip_swingup.cli import main

    assert main(["robustness", "--controllers", "pid"]) == 2
    assert "unknown controllers" in capsys.readouterr().err


def test_results_of_the_same_run_merge_and_others_refuse(tmp_path):
    from dip_swingup.cli import main

    a, b, c = tmp_path / "a.json", tmp_path / "b.json", tmp_path / "c.json"
    base = ["robustness", "--criteria", "delay", "--trials", "1", "--jobs", "1"]
    assert main(base + ["--controllers", "feedforward", "--json", str(a)]) == 0
    assert main(base + ["--controllers", "tvlqr", "--merge", str(a), "--json", str(b),
                        "--plots", str(tmp_path)]) == 0
    merged = json.loads(b.read_text())["criteria"]["delay"]["controllers"]
    assert set(merged) == {"feedforward", "tvlqr"}
    assert (tmp_path / "robustness.png").stat().st_size > 0
    assert main(["robustness", "--criteria", "delay", "--trials", "2", "--jobs", "1",
                 "--controllers", "tvlqr", "--merge", str(a), "--json", str(c)]) == 2


def test_parallel_trials_equal_the_serial_ones():
    import dataclasses

    from dip_env.robustness import run_trials

    sc = load_scenario("realistic")
    ctrl = make_controller("tvlqr", sc)
    serial = run_trials(ctrl, sc, trials=4, seed=5, n_jobs=1)
    parallel = run_trials(ctrl, sc, trials=4, seed=5, n_jobs=2)
    as_array = [np.array([dataclasses.astuple(r) for r in rs], float) for rs in (serial, parallel)]
    assert np.array_equal(*as_array, equal_nan=True)
