"""The Pontryagin TPBVP at t_f = 2.2 s: necessary conditions, cross-check, failures."""

import os

import numpy as np
import pytest

from controllers.errors import SolverDidNotConverge
from controllers.optimal.direct import solve_direct
from controllers.optimal.indirect import IndirectProblem, fit_costate, solve_indirect
from controllers.optimal.inversion import solve_inversion
from controllers.optimal.guesses import delayed
from controllers.optimal.swingup import SwingupSettings, solve
from dip_env.model import ChainDynamics

TF = 2.2


@pytest.fixture(scope="module")
def optimum():
    # The paper's fast path: its end state (pi, pi), the inversion-based guess straight
    # into the indirect solver.
    return solve(TF, winding=(1, 1), starts=("inversion",), direct_seed=False)


@pytest.fixture(scope="module")
def problem(optimum):
    return IndirectProblem(optimum.params)


@pytest.fixture(scope="module")
def direct_fine(optimum):
    return solve_direct(TF, optimum.params, guess=optimum, n_intervals=400)


def _z(tr, t):
    return np.vstack([tr.state(t).T, tr.costate_at(t).T])


def test_boundary_conditions(optimum):
    dyn = ChainDynamics(optimum.params)
    assert np.max(np.abs(optimum.x[0] - dyn.hanging_state)) < 1e-8
    assert np.max(np.abs(optimum.x[-1] - dyn.upright_state)) < 1e-8
    assert optimum.max_residual <= 1e-6
    assert optimum.extra["start"] == "inversion"
    assert optimum.settings["direct_seed"] is False
    assert "from the guess" in optimum.extra["starts"]["inversion"]["indirect"]


def test_optimal_effort_is_the_published_value(optimum):
    # The extremal the paper's start reaches for its end state (pi, pi) at 2.2 s:
    # 74.1594878 N^2 s, the Richardson limit of the direct transcription (100..800
    # intervals) and the indirect value at residuals 1e-6 and 1e-8 from two solvers
    # (README, "The optimal swing-up").
    assert optimum.cost == pytest.approx(74.1594878, abs=1e-6)
    assert f"{optimum.cost:.4f}" == "74.1595"


def test_direct_seed_reaches_the_same_extremal(optimum):
    seeded = solve(TF, winding=(1, 1), starts=("inversion",), coarse_intervals=50)
    assert seeded.settings["direct_seed"] is True
    assert "J_direct" in seeded.extra["starts"]["inversion"]
    assert seeded.cost == pytest.approx(optimum.cost, rel=1e-8)


def test_stationarity_against_the_direct_control(optimum, problem, direct_fine):
    # dH/du = u + lambda' B(x): evaluated with the *direct* method's control,
    # which never imposed the condition, along the indirect states and costates.
    t = np.linspace(0.0, TF, 301)
    residual = problem.dH_du(_z(optimum, t), direct_fine.control(t))
    assert np.max(np.abs(residual)) < 1e-3 * np.max(np.abs(direct_fine.control(t)))


def test_hamiltonian_constant(optimum, problem):
    # Autonomous problem: H is a first integral of the canonical equations.
    t = np.linspace(0.0, TF, 1001)
    H = problem.hamiltonian(_z(optimum, t))
    assert np.ptp(H) < 1e-4 * np.max(np.abs(H))


def test_cost_matches_direct_transcription(optimum, direct_fine):
    # Hermite-Simpson is fourth order: with 400 intervals the error of J is far
    # below 1e-4 relative (9e-8; the 200-interval value is 1.4e-6 below the optimum).
    assert direct_fine.cost == pytest.approx(optimum.cost, rel=1e-4)
    assert direct_fine.cart_range == pytest.approx(optimum.cart_range, rel=1e-3)


def test_direct_multipliers_estimate_the_costate(optimum, direct_fine):
    t = np.linspace(0.05, TF - 0.05, 50)
    lam_ind, lam_dir = optimum.costate_at(t), direct_fine.costate_at(t)
    assert np.max(np.abs(lam_ind - lam_dir)) < 1e-2 * np.max(np.abs(lam_ind))


def test_optimal_beats_inversion(optimum):
    inversion = solve_inversion(TF)
    assert optimum.cost < 0.5 * inversion.cost
    assert optimum.extra["inversion"]["cost"] == pytest.approx(inversion.cost)


def test_non_convergence_raises_with_diagnostics(optimum):
    direct = solve_direct(TF, optimum.params, guess=optimum, n_intervals=50)
    with pytest.raises(SolverDidNotConverge) as info:
        solve_indirect(direct, max_nodes=60, n_nodes=51)
    err = info.value
    assert err.tf == TF and err.mesh_size > 0 and err.method == "indirect"
    assert "tf=2.2" in str(err)


def test_absurd_swing_up_time_fails_cleanly(optimum):
    with pytest.raises(SolverDidNotConverge):
        solve_indirect(optimum, tf=0.3, max_nodes=500)


def test_delayed_start_is_feasible(optimum):
    late = delayed(optimum, 2.5)
    dyn = ChainDynamics(optimum.params)
    np.testing.assert_allclose(late.state(0.2), dyn.hanging_state, atol=1e-12)
    np.testing.assert_allclose(late.state(2.5), dyn.upright_state, atol=1e-8)
    np.testing.assert_allclose(late.state(0.3 + 1.0), optimum.state(1.0), atol=1e-12)
    with pytest.raises(ValueError, match="delay"):
        delayed(optimum, 2.0)


def test_guess_type_checked():
    with pytest.raises(TypeError, match="Trajectory"):
        solve_indirect(np.zeros((3, 3)))


def test_fit_costate_recovers_the_costate_of_an_extremal(optimum, problem):
    # Along an extremal the costate solves the linear equation lambda' = -A' lambda
    # exactly and u = -B' lambda, so the least-squares fit must give it back.
    t = np.linspace(0.0, TF, 401)
    lam = fit_costate(optimum, t, problem)
    exact = optimum.costate_at(t).T
    assert np.max(np.abs(lam - exact)) < 1e-4 * np.max(np.abs(exact))


def test_scipy_solver_reaches_the_same_extremal(optimum):
    seed = solve_direct(TF, optimum.params, guess=solve_inversion(TF), n_intervals=50)
    ref = solve_indirect(seed, solver="scipy")
    assert ref.settings["solver"] == "scipy" and optimum.settings["solver"] == "collocation"
    assert ref.cost == pytest.approx(optimum.cost, rel=1e-7)
    t = np.linspace(0.0, TF, 201)
    np.testing.assert_allclose(ref.state(t), optimum.state(t), atol=1e-5)


def test_unknown_solver_rejected(optimum):
    with pytest.raises(ValueError, match="solver"):
        solve_indirect(optimum, solver="shooting")


def test_standalone_solve_is_not_worse_than_a_delayed_shorter_swing_up():
    # Waiting while hanging is free, so J*(3.0) <= J*(2.5): the "delayed" start
    # must give solve() that on its own.
    short = solve(SwingupSettings().delay_from_tf, winding=(1, 1), library=False)
    long = solve(3.0, winding=(1, 1), library=False)
    assert long.cost <= short.cost * (1 + 1e-9)
    assert long.extra["starts"]["delayed"]["J_direct"] > 0
    assert "skipped" in short.extra["starts"]["delayed"]


def test_fit_costate_rejects_bad_times(optimum, problem):
    with pytest.raises(ValueError, match="increasing"):
        fit_costate(optimum, np.array([0.0, 1.0, 0.5]), problem)
    with pytest.raises(ValueError, match="max_step"):
        fit_costate(optimum, np.linspace(0.0, TF, 11), problem, max_step=0.0)


def test_jit_falls_back_to_the_uncompiled_function(monkeypatch, problem):
    import controllers.optimal._bvp as bvp

    monkeypatch.setattr(bvp.shutil, "which", lambda _name: None)
    assert bvp.jit_compiled(problem._rhs) is problem._rhs
    monkeypatch.undo()
    monkeypatch.setenv(bvp.JIT_ENV, "0")
    assert bvp.jit_compiled(problem._rhs) is problem._rhs


def test_jit_compiled_function_agrees_with_casadi(problem):
    import shutil

    import controllers.optimal._bvp as bvp

    if shutil.which("gcc") is None:
        pytest.skip("no C compiler")
    z = np.random.default_rng(0).normal(size=(2 * problem.n_state, 7))
    fast = bvp.jit_compiled(problem._rhs_jac_nz)
    assert fast is not problem._rhs_jac_nz and "tpbvp_jac_nz" in bvp.JIT_BUILD_SECONDS
    np.testing.assert_allclose(np.asarray(fast(z)), np.asarray(problem._rhs_jac_nz(z)),
                               rtol=1e-12, atol=1e-12)


def test_compiled_functions_are_kept_between_processes(tmp_path, monkeypatch, problem):
    # The first build compiles into the cache folder, the next one (as a fresh process
    # would) loads the same file instead of compiling again.
    import shutil

    import controllers.optimal._bvp as bvp

    if shutil.which("gcc") is None:
        pytest.skip("no C compiler")
    monkeypatch.setenv(bvp.JIT_CACHE_ENV, str(tmp_path))
    bvp.jit_compiled(problem._rhs)
    assert bvp.JIT_SOURCE["tpbvp_rhs"] == "compiled"
    files = sorted(p.name for p in tmp_path.iterdir() if p.is_file())
    assert len(files) == 1 and files[0].startswith("tpbvp_rhs_") and files[0].endswith(".so")
    again = bvp.jit_compiled(problem._rhs)
    assert bvp.JIT_SOURCE["tpbvp_rhs"] == "cached"
    z = np.random.default_rng(2).normal(size=(2 * problem.n_state, 5))
    np.testing.assert_allclose(np.asarray(again(z)), np.asarray(problem._rhs(z)),
                               rtol=1e-13, atol=1e-13)


def _compile_in_a_process(folder, barrier, results):
    import time

    import controllers.optimal._bvp as bvp

    os.environ[bvp.JIT_CACHE_ENV] = folder

    def code():  # slow, so that the other process arrives while this one compiles
        time.sleep(0.5)
        return "double twice(double x) { return 2 * x; }\n"

    barrier.wait()
    results.put(bvp.shared_library("twice", code, key="twice v1")[1])


def test_processes_needing_a_library_at_once_compile_it_once(tmp_path):
    # Two workers of one solve (jobs=2) need the same functions at the same moment: one
    # compiles, the other waits and loads its library, instead of both compiling.
    import multiprocessing
    import shutil

    if shutil.which("gcc") is None:
        pytest.skip("no C compiler")
    ctx = multiprocessing.get_context("fork")
    barrier, results = ctx.Barrier(2), ctx.Queue()
    workers = [ctx.Process(target=_compile_in_a_process, args=(str(tmp_path), barrier, results))
               for _ in range(2)]
    for w in workers:
        w.start()
    for w in workers:
        w.join(60)
    assert [w.exitcode for w in workers] == [0, 0]
    assert sorted([results.get(timeout=5), results.get(timeout=5)]) == [False, True]
    assert len([p for p in tmp_path.iterdir() if p.suffix == ".so"]) == 1


def test_functions_compiled_side_by_side_agree_with_casadi(tmp_path, monkeypatch, problem):
    # jit_functions compiles what is not cached in parallel, at the solvers' -O1: the same
    # bits as CasADi's virtual machine, and cached for the next process.
    import shutil

    import casadi as ca

    import controllers.optimal._bvp as bvp

    if shutil.which("gcc") is None:
        pytest.skip("no C compiler")
    monkeypatch.setenv(bvp.JIT_CACHE_ENV, str(tmp_path))
    z = ca.SX.sym("z", 2 * problem.n_state)
    functions = {"rhs": ca.Function("par_rhs", [z], [problem._rhs(z)]),
                 "jac": ca.Function("par_jac", [z], [problem._rhs_jac_nz(z)]),
                 "u": ca.Function("par_u", [z], [problem._u(z)])}
    names = {label: fn.name() for label, fn in functions.items()}
    compiled = bvp.jit_functions(names, "side by side v1", lambda: functions)
    assert all(bvp.JIT_SOURCE[name] == "compiled" for name in names.values())
    assert all(bvp.is_cached(name, f"side by side v1\n{name}") for name in names.values())
    x = np.random.default_rng(3).normal(size=2 * problem.n_state)
    for label, fn in functions.items():
        np.testing.assert_array_equal(np.asarray(compiled[label](x)), np.asarray(fn(x)))


def test_the_clocked_optimisation_gives_the_kernels_bits(tmp_path, monkeypatch, problem):
    # The re-plan's functions are compiled at -O2, the solvers' at -O1: the same results.
    import shutil

    import controllers.optimal._bvp as bvp

    if shutil.which("gcc") is None:
        pytest.skip("no C compiler")
    monkeypatch.setenv(bvp.JIT_CACHE_ENV, str(tmp_path))
    fast = bvp.jit_compiled(problem._rhs_jac_nz, bvp.CLOCKED_OPTIMIZATION)
    kernel = bvp.jit_compiled(problem._rhs_jac_nz)
    assert len([p for p in tmp_path.iterdir() if p.suffix == ".so"]) == 2
    z = np.random.default_rng(4).normal(size=(2 * problem.n_state, 50))
    np.testing.assert_array_equal(np.asarray(fast(z)), np.asarray(kernel(z)))


def test_batch_evaluator_matches_casadi(problem):
    # Dense and sparse outputs, and the fallback for a call it does not handle.
    from controllers.optimal._bvp import BatchEvaluator

    z = np.random.default_rng(1).normal(size=(2 * problem.n_state, 9))
    for fn in (problem._rhs, problem._rhs_jac_nz, problem._rhs_jac):
        fast = BatchEvaluator(fn)
        np.testing.assert_array_equal(fast(z), np.asarray(fn(z)))
    fast = BatchEvaluator(problem._rhs)
    np.testing.assert_array_equal(np.asarray(fast(z[:, 0])), np.asarray(problem._rhs(z[:, 0])))


def _other_pendulum(cart_mass):
    from dataclasses import replace

    from dip_env.model import PendulumParams

    return replace(PendulumParams(), cart_mass=cart_mass, link_masses=(0.6, 0.4))


def test_batch_evaluator_takes_fixed_inputs():
    import casadi as ca

    from controllers.optimal._bvp import BatchEvaluator

    y, c = ca.SX.sym("y", 2), ca.SX.sym("c", 3)
    fn = ca.Function("f", [y, c], [ca.vertcat(y[0] * c[0] + c[2], ca.sin(y[1]) * c[1])])
    values = np.array([2.0, -1.0, 0.5])
    fast = BatchEvaluator(fn, (values,))
    y_cols = np.random.default_rng(3).normal(size=(2, 6))
    np.testing.assert_array_equal(fast(y_cols), np.asarray(fn(y_cols, np.tile(values[:, None],
                                                                          (1, 6)))))
    np.testing.assert_array_equal(np.asarray(fast(y_cols[:, 0])).ravel(),
                                  np.asarray(fn(y_cols[:, 0], values)).ravel())
    with pytest.raises(ValueError, match="fixed inputs"):
        BatchEvaluator(fn, (np.zeros(2),))


def test_a_new_pendulum_compiles_nothing_and_has_its_own_model():
    # The functions of a pendulum that is not shipped take its lumped parameters as an
    # input: two such pendulums share one compiled library (the shipped DIP's has its
    # numbers folded in), and each evaluates its own model.
    import controllers.optimal._bvp as bvp
    from controllers.optimal.inversion import InversionProblem
    from dip_env.model import is_shipped

    first, second = _other_pendulum(1.1), _other_pendulum(1.3)
    assert not is_shipped(first) and not is_shipped(second)
    a, b = IndirectProblem(first), IndirectProblem(second)
    for name in ("_rhs", "_rhs_jac_nz", "_u"):
        assert (bvp._shared_library(getattr(a, name))[0]
                == bvp._shared_library(getattr(b, name))[0])
    assert bvp._shared_library(IndirectProblem()._rhs)[0] != bvp._shared_library(a._rhs)[0]
    InversionProblem(first)
    InversionProblem(second)
    if bvp.jit_available():  # the second loads what the first compiled (or found)
        assert all(bvp.JIT_SOURCE[name] == "cached"
                   for name in ("internal_rhs", "internal_jac", "cart_force"))
    rng = np.random.default_rng(4)
    z = rng.normal(size=(2 * a.n_state, 8))
    x = z[:a.n_state]
    for params, prob in ((first, a), (second, b)):
        u = prob.control(z)
        np.testing.assert_allclose(prob.rhs(z)[:a.n_state], ChainDynamics(params).f(x, u),
                                   rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(prob.hamiltonian(z), 0.5 * u ** 2 + np.einsum(
            "im,im->m", z[a.n_state:], ChainDynamics(params).f(x, u)), rtol=1e-12, atol=1e-12)
    assert not np.allclose(a.rhs(z), b.rhs(z))


def test_a_new_pendulum_solves_as_with_its_numbers_folded_in(monkeypatch):
    # The same extremal as functions specialised to the pendulum find, to rounding.
    import dip_env.model as model
    from controllers.optimal import indirect, inversion

    params = _other_pendulum(1.1)
    kwargs = dict(winding=(1, 1), starts=("inversion",), direct_seed=False)
    parametric = solve(TF, params, **kwargs)
    monkeypatch.setattr(model, "is_shipped", lambda _params: True)
    indirect._problem.cache_clear()
    inversion._problem.cache_clear()
    try:
        assert indirect._problem(params)._values == ()
        folded = solve(TF, params, **kwargs)
    finally:
        indirect._problem.cache_clear()
        inversion._problem.cache_clear()
    assert folded.cost == pytest.approx(parametric.cost, rel=1e-10)
    np.testing.assert_allclose(folded.state(parametric.t), parametric.x, atol=1e-7)


def test_a_heavy_carts_costates_converge_to_their_round_off_floor():
    """A 10 kg cart under two 0.35 kg links: the costates are thousands, and Newton's relative
    residual stalls at its round-off floor (1e-10 to 4e-10), above the 1e-10 it asks for. The
    solve stops there instead of failing, and agrees with the direct transcription."""
    from dataclasses import replace

    from controllers.optimal.guesses import shape_guess
    from dip_env.model import PendulumParams

    heavy = replace(PendulumParams(), cart_mass=10.0, link_masses=(0.4, 0.3),
                    com_distances=(0.25, 0.25), joint_distances=(0.5,),
                    inertias=(0.00833, 0.00625), link_lengths=(0.5, 0.5), force_limit=150.0)
    direct = solve_direct(2.2, heavy, guess=shape_guess(2.2, heavy, "monotone"),
                          n_intervals=100, winding=(1, 1))
    assert np.abs(direct.costate).max() > 1e3
    optimum = solve_indirect(direct)
    assert optimum.max_residual <= 1e-6
    assert optimum.cost == pytest.approx(direct.cost, rel=1e-5)
