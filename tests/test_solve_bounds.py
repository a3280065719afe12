"""The swing-up pipeline's bounds: a time budget, one line when it fails, the delayed extremal
beyond the library's range, progress reports (the command's side: tests/test_cli_solve.py)."""

import time

import pytest

from controllers.errors import SolverDidNotConverge
from controllers.optimal.library import shipped_library
from controllers.optimal.swingup import DEFAULT_TIME_LIMIT, solve
from dip_swingup.cli import main


def test_the_error_keeps_its_attributes_and_the_detail():
    with pytest.raises(SolverDidNotConverge) as info:
        solve(0.3, starts=("inversion",), library=False, winding=(1, 1))
    exc = info.value
    assert str(exc) == exc.summary and "\n" not in exc.summary
    assert exc.tf == 0.3 and exc.method == "swing-up pipeline"
    assert "inversion" in exc.detail and "inversion" in exc.solver_message


def test_a_tiny_time_limit_returns_the_best_so_far():
    t0 = time.perf_counter()
    with pytest.warns(RuntimeWarning, match="time limit of 1e-09 s ran out"):
        best = solve(2.2, time_limit=1e-9)
    assert time.perf_counter() - t0 < 10
    # The first winding's library start runs whatever the budget; the second is not tried.
    assert best.extra["winding"] == [1, 1] and f"{best.cost:.4f}" == "57.0898"
    assert best.extra["windings"]["1,-1"] == {"error": "not tried: time limit"}
    assert best.extra["time_limit"]["not_tried"] == ["winding 1,-1"]


def test_a_tiny_time_limit_without_an_extremal_is_one_line():
    t0 = time.perf_counter()
    with pytest.raises(SolverDidNotConverge) as info:
        solve(0.3, library=False, winding=(1, 1), time_limit=1e-9)
    assert time.perf_counter() - t0 < 10
    line = str(info.value)
    assert "\n" not in line and "time limit of 1e-09 s ran out" in line
    assert "--time-limit" in line and "tried 1 of 1 winding(s), 1 start(s)" in line


def test_time_limit_is_checked():
    with pytest.raises(ValueError, match="time_limit"):
        solve(2.2, time_limit=0)
    assert main(["solve", "--time-limit", "-1"]) == 2
    assert DEFAULT_TIME_LIMIT == 300


def test_far_beyond_the_library_the_stored_extremal_starts_late():
    bound, index = shipped_library().bound(30.0, (1, -1))
    # With no time left for the refinement, the stored 6 s extremal, started late, is the
    # answer (at its stored J), costates and all.
    with pytest.warns(RuntimeWarning, match="time limit"):
        best = solve(30.0, winding=(1, -1), time_limit=1e-9)
    assert best.method == "delayed" and best.extra["delayed_from"] == 6.0 and best.tf == 30.0
    assert best.cost == bound and best.extra["starts"]["library"]["attempts"][-1] == (
        "refinement from t_f = 6 started late not run: time limit")
    assert best.x[0].tolist() == [0.0] * 6 and best.u[0] == 0.0 and best.t[-1] == 30.0
    assert best.costate.shape == best.x.shape


def test_the_refinement_horizon_is_bounded(monkeypatch):
    import controllers.optimal.swingup as swingup

    # Refined on BEYOND_REFINE_FACTOR x 6 s at most (9 s; here 6 s, to be quick), then
    # started late.
    monkeypatch.setattr(swingup, "BEYOND_REFINE_FACTOR", 1.0)
    bound, _ = shipped_library().bound(20.0, (1, -1))
    best = solve(20.0, winding=(1, -1))
    assert best.method == "delayed" and best.extra["delayed_from"] == 6.0
    assert best.cost <= bound * (1 + 1e-7)


def test_progress_reports_each_step():
    steps = []
    solve(2.2, progress=lambda *a: steps.append(a))
    # The best J so far is the cheapest of the windings finished.
    assert [s[:2] for s in steps] == [("1,1", "library"), ("1,-1", "library")]
    assert steps[0][2] is None and f"{steps[1][2]:.4f}" == "57.0898"


def test_the_error_crosses_process_boundaries():
    import pickle

    exc = SolverDidNotConverge("direct", 3.0, 0.5, 101, "Maximum_Iterations_Exceeded",
                               summary="one line")
    copy = pickle.loads(pickle.dumps(exc))
    assert type(copy) is SolverDidNotConverge and str(copy) == "one line"
    assert (copy.detail, copy.tf, copy.mesh_size) == (exc.detail, 3.0, 101)


def test_windings_in_processes_give_the_same_answer():
    """A pendulum no library applies to: one winding per process, the same extremals, and
    the budget's counts as in one process."""
    from dataclasses import replace

    from dip_env.model import PendulumParams

    params = replace(PendulumParams(), cart_mass=PendulumParams().cart_mass * 1.1)
    kwargs = dict(starts=("monotone",), time_limit=None)
    serial, parallel = (solve(2.2, params, jobs=jobs, **kwargs) for jobs in (1, 2))
    assert parallel.cost == pytest.approx(serial.cost, rel=1e-12)
    assert parallel.extra["winding"] == serial.extra["winding"]
    for key, entry in serial.extra["windings"].items():
        assert parallel.extra["windings"][key]["J"] == pytest.approx(entry["J"], rel=1e-12)
    steps = []
    solve(2.2, params, jobs=2, progress=lambda *a: steps.append(a), **kwargs)
    assert [step[:2] for step in steps] == [
        ("all", "2 windings in 2 processes"), ("all", "winding 1,1 done (1 of 2)"),
        ("all", "winding 1,-1 done (2 of 2)")]
    assert steps[2][2] == pytest.approx(serial.cost, rel=1e-12)  # the best J so far
    with pytest.raises(ValueError, match="jobs must be a positive integer"):
        solve(2.2, params, jobs=0)


def test_windings_in_processes_keep_the_deadline():
    """Every process works to the caller's deadline: with a tiny budget the first winding
    tries its first step, as in one process, and the others are not tried; the one line
    says the same as in one process."""
    from dataclasses import replace

    from dip_env.model import PendulumParams

    params = replace(PendulumParams(), cart_mass=PendulumParams().cart_mass * 1.1)
    lines = []
    for jobs in (1, 2):
        with pytest.raises(SolverDidNotConverge) as info:
            solve(2.2, params, starts=("monotone",), time_limit=1e-9, jobs=jobs)
        lines.append(str(info.value))
    assert lines[0] == lines[1]
    assert "tried 1 of 2 winding(s), 1 start(s)" in lines[1] and "winding 1,-1" in lines[1]


def test_far_beyond_the_cold_range_the_cheaper_optimum_starts_late():
    """A pendulum with no library: the starts solve at the delayed start's time and at the
    longest cold t_f, and the cheaper optimum is started late, not solved over 30 s."""
    from dataclasses import replace

    from controllers.optimal.swingup_settings import SwingupSettings
    from dip_env.model import PendulumParams

    params = replace(PendulumParams(), cart_mass=0.85)
    settings = SwingupSettings.for_pendulum(params)
    assert settings.longest_cold_tf == pytest.approx(6.0, rel=0.05)  # the DIP's, time-scaled
    best = solve(30.0, params, winding=(1, 1), starts=("library", "monotone", "delayed"))
    there = best.extra["starts"]["delayed"]
    assert set(there["J_at"]) == {f"{settings.delay_from_tf:g}", f"{settings.longest_cold_tf:g}"}
    assert best.method == "delayed" and best.tf == 30.0
    assert best.extra["delayed_from"] == there["started_late_from"]
    assert best.cost == min(there["J_at"].values())
    assert best.x[0].tolist() == [0.0] * 6 and best.u[0] == 0.0


def test_the_failure_line_does_not_suggest_a_longer_t_f_beyond_the_cold_range():
    from controllers.optimal._budget import SolveBudget, failure_line

    budget = SolveBudget(None, None)
    assert "a longer t_f" in failure_line(3.0, None, 2, budget, longest_cold_tf=6.0)
    far = failure_line(30.0, None, 2, budget, longest_cold_tf=6.0)
    assert "longer t_f" not in far and far.endswith("try other starts (--starts)")
