"""The robustness benchmark's bookkeeping: scenarios, seeding, intervals, the CLI."""

import json
import math

import numpy as np
import pytest

from dip_swingup.catalog import make_controller
from dip_env.bench import (CRITERIA, criterion_scenarios, env_kwargs, load_scenario,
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

    from dip_env.bench import run_trials

    sc = load_scenario("realistic")
    ctrl = make_controller("tvlqr", sc)
    serial = run_trials(ctrl, sc, trials=4, seed=5, n_jobs=1)
    parallel = run_trials(ctrl, sc, trials=4, seed=5, n_jobs=2)
    as_array = [np.array([dataclasses.astuple(r) for r in rs], float) for rs in (serial, parallel)]
    assert np.array_equal(*as_array, equal_nan=True)


def test_a_family_draws_each_range_per_trial_and_seeded():
    from dip_env.bench import has_ranges, nominal_scenario, trial_scenario

    lab = load_scenario("lab")
    assert has_ranges(lab) and not has_ranges(load_scenario("realistic"))
    a, b = trial_scenario(lab, 0, 1), trial_scenario(lab, 0, 1)
    assert a == b and not has_ranges(a)
    others = [trial_scenario(lab, 0, i) for i in range(20)]
    frictions = [o["cart_friction"] for o in others]
    assert len(set(frictions)) == 20 and all(0.5 <= f <= 2.0 for f in frictions)
    assert all(o["delay"] in (0.0, 0.005, 0.01) for o in others)
    assert {o["delay"] for o in others} == {0.0, 0.005, 0.01}
    lo, hi = lab["quantization"][1]
    assert all(lo <= o["quantization"][1] <= hi for o in others)
    middle = nominal_scenario(lab)
    assert middle["cart_friction"] == 1.25 and middle["delay"] == 0.005
    # A scenario without ranges draws nothing: its trials are those of before families.
    realistic = load_scenario("realistic")
    assert trial_scenario(realistic, 0, 3) is realistic


@pytest.mark.parametrize("bad, message", [
    ({"cart_friction": [2.0, 1.0]}, "lo <= hi"),
    ({"cart_friction": [-1.0, 1.0]}, "non-negative"),
    ({"position_noise": [[0.001, 0.002, 0.003], 0.0]}, "range"),
    ({"delay": [0.0, 0.007]}, "whole number of control periods"),
    ({"param_scales": {"m1": [0.0, 1.1]}}, "positive"),
    ({"rate_measurement": "tachometer"}, "rate_measurement"),
])
def test_bad_ranges_say_what_is_wrong(bad, message):
    with pytest.raises(ValueError, match=message):
        validate_scenario({"name": "bad", **bad})


def test_differenced_rates_are_what_a_rig_driver_computes():
    import gymnasium as gym

    kwargs = dict(obs_noise=[1e-3, 2e-3, 2e-3, 0.5, 0.5, 0.5], obs_quantization=[1e-4, 1.5e-3, 1.5e-3],
                  control_period=0.005)
    sensor = gym.make("DIPSwingUp-v0", **kwargs)
    diff = gym.make("DIPSwingUp-v0", rate_measurement="difference", **kwargs)
    none = gym.make("DIPSwingUp-v0", rate_measurement="none", **kwargs)
    _, i_s = sensor.reset(seed=4)
    _, i_d = diff.reset(seed=4)
    none.reset(seed=4)
    assert np.all(i_d["measured_state"][3:] == 0.0)
    previous = i_d["measured_state"][:3]
    for k in range(30):
        u = [20.0 * np.sin(0.3 * k)]
        _, _, _, _, i_s = sensor.step(u)
        o_d, _, _, _, i_d = diff.step(u)
        o_n, _, _, _, _ = none.step(u)
        # Same noise stream in every mode: the same measured positions.
        assert np.array_equal(i_s["measured_state"][:3], i_d["measured_state"][:3])
        assert np.allclose(i_d["measured_state"][3:], (i_d["measured_state"][:3] - previous) / 0.005)
        assert np.array_equal(o_d[5:], i_d["measured_state"][3:])
        assert np.all(o_n[5:] == 0.0)
        previous = i_d["measured_state"][:3]
    for env in (sensor, diff, none):
        env.close()


def test_the_residual_is_the_rms_upright_error_over_the_success_window(nominal):
    from dip_env.model import upright_error

    controller = make_controller("tvlqr", nominal)
    record = []
    result = run_trial(controller, nominal, seed=2, trial=0, record=record)
    window = int(round(nominal["success_window"] / nominal["control_period"]))
    worst = np.array([upright_error(x[1:3]).max() for _, x, _ in record[-window:]])
    assert result.success
    assert result.residual_rms == pytest.approx(np.sqrt(np.mean(worst ** 2)), rel=1e-12)
    assert 0 < result.residual_rms < 0.01


class _Clock:
    """A perf_counter that only the controller below moves: timing without machine speed."""

    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


class _SlowReplanner:
    """Takes 1 ms a call, and 31 ms at step 5, 30 of them declared background work."""

    background_lead = 0.01

    def __init__(self, clock):
        self.clock = clock

    def reset(self):
        self._last = 0.0

    def act(self, t, observation):
        self._last = 0.03 if round(t / 0.005) == 5 else 0.0
        self.clock.now += 0.001 + self._last
        return 0.0

    def background_seconds(self):
        return self._last


def test_timing_separates_declared_background_work_and_counts_its_misses(nominal, monkeypatch):
    import dip_env.bench.rollout as harness
    from dip_env.bench import summarise_timing, time_controller

    clock = _Clock()
    monkeypatch.setattr(harness.time, "perf_counter", clock)
    stats = summarise_timing(time_controller(_SlowReplanner(clock), nominal, runs=2),
                             nominal["control_period"])
    assert stats["timed_runs"] == 2
    assert stats["act_ms_p50"] == pytest.approx(1.0) and stats["act_ms_max"] == pytest.approx(1.0)
    assert stats["deadline_misses_per_run"] == 0
    assert stats["background_lead_ms"] == pytest.approx(10.0)
    assert stats["background_misses"] == 2 and stats["background_ms_max"] == pytest.approx(30.0)
    plain = summarise_timing(time_controller(make_controller("feedforward", nominal), nominal,
                                             runs=1), nominal["control_period"])
    assert plain["background_ms_max"] is None and plain["background_misses"] is None


def test_a_controller_that_cannot_be_built_gets_a_row_and_the_others_run(tmp_path, capsys):
    from dip_swingup.cli import main

    out = tmp_path / "tip.json"
    # The inversion-based feedforward has no reference at 3.0 s on the triple.
    assert main(["robustness", "--scenario", "tip-realistic", "--controllers",
                 "tvlqr,tvlqr-inversion", "--trials", "2", "--jobs", "1",
                 "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["controllers"]["tvlqr"]["trials"] == 2
    why = data["controllers"]["tvlqr-inversion"]
    assert set(why) == {"unavailable"} and "did not converge" in why["unavailable"]
    lines = capsys.readouterr().out.splitlines()
    assert any(line.strip().startswith("tvlqr:") for line in lines)
    assert any(line.strip().startswith("tvlqr-inversion: unavailable: ") for line in lines)


def _entry(trials=2, successes=1):
    from dip_env.bench import SUMMARY_KEYS, TIMING_KEYS

    entry = dict.fromkeys(SUMMARY_KEYS + TIMING_KEYS, 0.0)
    return {**entry, "trials": trials, "successes": successes, "success_rate": successes / trials,
            "residual_rms_median": None, "background_ms_max": None}


def test_unavailable_entries_check_merge_and_print():
    from dip_env.bench import check_results_schema, merge_results, summary_lines

    run = {"scenario": "s", "pendulum": "dip", "winding": "best", "seed": 0}
    a = {**run, "controllers": {"tvlqr": _entry(), "tvlqr-inversion": {"unavailable": "no"}}}
    b = {**run, "controllers": {"rl": _entry(), "tvlqr-inversion": {"unavailable": "still no"}}}
    check_results_schema(a)
    merged = merge_results(a, b)
    assert merged["controllers"]["tvlqr-inversion"] == {"unavailable": "still no"}
    assert set(merged["controllers"]) == {"tvlqr", "tvlqr-inversion", "rl"}
    lines = summary_lines(merged)
    assert lines[1] == " tvlqr-inversion: unavailable: still no"
    with pytest.raises(ValueError, match="must be a string"):
        check_results_schema({**run, "controllers": {"x": {"unavailable": 3}}})
    with pytest.raises(ValueError, match="summary keys"):
        check_results_schema({**run, "controllers": {"x": {"unavailable": "no", "trials": 2}}})
    with pytest.raises(ValueError, match="numbers of trials differ"):
        merge_results(a, {**run, "controllers": {"rl": _entry(trials=3)}})


def test_an_unavailable_level_of_a_sweep_is_a_gap(tmp_path):
    from dip_env.bench import SUMMARY_KEYS, check_results_schema, merge_results, summary_lines
    from dip_env.plots import plot_robustness

    stats = {k: _entry()[k] for k in SUMMARY_KEYS}
    sweep = {"pendulum": "dip", "winding": "best", "seed": 0, "trials": 2,
             "criteria": {"delay": {"levels": [0.0, 0.01, 0.02], "controllers": {
                 "tvlqr": [stats, {"unavailable": "no swing-up"},
                           {"unavailable": "no swing-up"}]}}}}
    check_results_schema(sweep)
    assert merge_results(sweep, sweep) == sweep
    assert [line.strip() for line in summary_lines(sweep)] == [
        "delay", "tvlqr: levels [0.0, 0.01, 0.02] -> 0.50 - -",
        "unavailable at [0.01, 0.02]: no swing-up"]
    plot_robustness(sweep, tmp_path / "sweep.png")
    assert (tmp_path / "sweep.png").stat().st_size > 0


def test_a_run_where_no_controller_can_be_built_says_why(nominal):
    from dip_env.bench import run_scenario

    def build(name, scenario):
        raise LookupError(f"{name} is not here\nsecond line")

    with pytest.raises(ValueError, match=r"no controller could be built: a: a is not here; b: b"):
        run_scenario(["a", "b"], build, nominal, trials=1, unavailable=(LookupError,))
    with pytest.raises(LookupError):
        run_scenario(["a"], build, nominal, trials=1)


def test_a_sweep_with_carried_levels_merges_only_with_another_such():
    from dip_env.bench import SUMMARY_KEYS, merge_results
    from dip_env.bench.results import LEVELS_CARRIED

    stats = {k: _entry()[k] for k in SUMMARY_KEYS}
    sweep = {"pendulum": "light_dip", "winding": "best", "seed": 0, "trials": 2,
             "criteria": {"delay": {"levels": [0.0], "controllers": {"tvlqr": [stats]}}}}
    carried = {**sweep, LEVELS_CARRIED: True}
    assert merge_results(carried, carried)[LEVELS_CARRIED] is True
    with pytest.raises(ValueError, match="carried to the pendulum"):
        merge_results(sweep, carried)
