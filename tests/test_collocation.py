"""The collocation solver's fast linear algebra: block loops, band LU, eliminated stages,
per-interval kernels, each against the plain computation it replaces."""

import shutil

import casadi as ca
import numpy as np
import pytest

import controllers.optimal._lapack_batch as lapack_batch
from controllers.optimal._bvp import JIT_ENV, constant_jacobian_rows
from controllers.optimal._collocation import GaussCollocation
from controllers.optimal._elimination import StageElimination, _acyclic
from controllers.optimal.inversion import _cart_bases, cart_basis

# A small BVP with every kind of linear row: q' = v and a' = v (eliminated, depending on
# the kept v), b' = -a (a chain: eliminated, depending on an eliminated one), v' nonlinear
# and coupled to b (so the reduced block has terms through the chain).
#   y = [q, v, a, b], q(0) = 0, q(T) = 1, a(0) = 0.5, b(0) = 0, T = 1.5.
_Y = ca.SX.sym("y", 4)
_F = ca.vertcat(_Y[1], -ca.sin(_Y[0]) + 0.3 * _Y[3] + 0.1 * _Y[1] ** 2, _Y[1], -_Y[2])
_JAC = ca.jacobian(_F, _Y)
_ROWS, _COLS = (np.array(a, dtype=int) for a in _JAC.sparsity().get_triplet())
_RHS = ca.Function("small_rhs", [_Y], [_F])
_JAC_NZ = ca.Function("small_jac", [_Y], [_JAC.nz[:]])
_BC = (np.array([[1, 0, 0, 0], [0, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]]),
       np.array([[0, 0, 0, 0], [1, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0.0]]),
       np.zeros((4, 0)), np.array([0.0, 1.0, 0.5, 0.0]))


def _solver(linear=False, kernels=False, stages=5):
    return GaussCollocation(
        lambda _t, y, _p: np.asarray(_RHS(y)), lambda _t, y, _p: (np.asarray(_JAC_NZ(y)), None),
        _BC, stages=stages, jac_sparsity=(_ROWS, _COLS),
        linear_rows=constant_jacobian_rows(_F, _Y) if linear else None,
        rhs_expression=(_Y, _F) if kernels else None)


def _guess(t):
    t = np.atleast_1d(t)
    return np.vstack([t / 1.5, np.full_like(t, 1 / 1.5), np.full_like(t, 0.5), -0.5 * t])


def _solve(col, K=6):
    return col.solve(np.linspace(0.0, 1.5, K + 1), _guess, tol=1e-8)


def test_linear_rows_are_found_and_chains_kept_acyclic():
    rows = constant_jacobian_rows(_F, _Y)
    assert sorted(rows) == [0, 2, 3]
    np.testing.assert_array_equal(rows[0], [0, 1, 0, 0])
    np.testing.assert_array_equal(rows[3], [0, 0, -1, 0])
    elim = StageElimination(4, 5, 0, _solver().C, _solver().E, _ROWS, _COLS, rows)
    np.testing.assert_array_equal(elim.elim, [0, 2, 3])
    np.testing.assert_array_equal(elim.kept, [1])
    assert elim.size == 5 and elim.n_ke == 2  # v' depends on q and b
    L = np.zeros((5, 5))
    L[0, 1] = L[1, 0] = L[2, 0] = L[3, 3] = L[4, 2] = 1.0  # 0 <-> 1 a cycle, 3 on itself
    kept = _acyclic(L, [0, 1, 2, 3, 4])
    assert kept in ([1, 2, 4], [0, 2, 4]) and 3 not in kept


@pytest.mark.parametrize("kernels", [False, True])
def test_eliminated_stages_give_the_same_newton_iterates(kernels):
    # The elimination is exact: the same Newton steps, so the same iterations, meshes and
    # solution, up to rounding.
    plain = _solve(_solver())
    fast = _solve(_solver(linear=True, kernels=kernels))
    assert plain.converged and fast.converged
    assert fast.meshes == plain.meshes and fast.newton_iterations == plain.newton_iterations
    np.testing.assert_allclose(fast.values, plain.values, rtol=0, atol=1e-11)
    np.testing.assert_allclose(fast.rms_residuals, plain.rms_residuals, rtol=0, atol=1e-13)
    # the solution solves the BVP: a = q + 0.5, b(0) = 0, q(T) = 1
    y = fast(np.linspace(0, 1.5, 7))
    np.testing.assert_allclose(y[2] - y[0], 0.5, atol=1e-10)
    assert abs(y[3, 0]) < 1e-10 and abs(y[0, -1] - 1.0) < 1e-10


def test_band_lu_of_the_condensed_system_matches_superlu():
    col = _solver(linear=True)
    K = 6
    assert col._pattern(K)["band"] is not None  # separated boundary conditions
    banded = _solve(col, K)
    other = _solver(linear=True)
    other._pattern(K)["band"] = None
    for k in (12, 13, 14, 15, 16, 17, 18, 20, 24, 30):  # the refined meshes, whichever
        other._pattern(k)["band"] = None
    sparse = _solve(other, K)
    assert banded.meshes == sparse.meshes
    np.testing.assert_allclose(banded.values, sparse.values, rtol=0, atol=1e-11)


def test_kernels_without_a_compiler_give_the_same_results(monkeypatch):
    compiled = _solve(_solver(linear=True, kernels=True))
    monkeypatch.setenv(JIT_ENV, "0")
    virtual = _solve(_solver(linear=True, kernels=True))
    np.testing.assert_array_equal(virtual.values, compiled.values)
    np.testing.assert_array_equal(virtual.rms_residuals, compiled.rms_residuals)


def test_block_loops_match_scipys_lapack_calls(monkeypatch):
    # The compiled loops call the same LAPACK routines as scipy's wrappers: the same bits.
    if shutil.which("gcc") is None:
        pytest.skip("no C compiler")
    assert lapack_batch.compiled()
    rng = np.random.default_rng(3)
    K, n, nrhs = 7, 13, 4
    A = rng.normal(size=(K, n * n)) + 4 * np.eye(n).ravel()
    B = rng.normal(size=(K, nrhs, n))
    R = rng.normal(size=(K, n))
    results = []
    for use_loops in (True, False):
        if not use_loops:
            monkeypatch.setitem(lapack_batch._STATE, "lib", None)
        a, b, r = A.copy(), B.copy(), R.copy()
        factors = lapack_batch.BlockFactors(n, K)
        assert lapack_batch.factorize_blocks(factors, np.arange(K), a, np.empty((K, n), np.int32),
                                             b) == -1
        factors.solve(r)
        results.append((b, r))
    np.testing.assert_array_equal(results[0][0], results[1][0])
    np.testing.assert_array_equal(results[0][1], results[1][1])
    expected = np.linalg.solve(A.reshape(K, n, n).transpose(0, 2, 1), R[..., None])[..., 0]
    np.testing.assert_allclose(results[0][1], expected, rtol=1e-10, atol=1e-12)


def test_singular_block_is_reported():
    K, n = 3, 4
    A = np.tile(np.eye(n).ravel(), (K, 1))
    A[1] = 0.0
    factors = lapack_batch.BlockFactors(n, K)
    assert lapack_batch.factorize_blocks(factors, np.arange(K), A, np.empty((K, n), np.int32),
                                         np.ones((K, 1, n))) == 1


def test_cart_bases_are_cart_basis_for_every_derivative():
    t = np.random.default_rng(4).uniform(0, 3, 57)
    for tf in (1.7, 2.2, 3.9):
        bases = _cart_bases(t, tf, 4)
        for d in range(3):
            np.testing.assert_array_equal(bases[d], cart_basis(t, tf, 4, d))


def test_eliminated_stages_with_a_parameter():
    # v' = -sin q + 0.3 b + 0.1 v^2 + p with p unknown and v(0) = 0.2 besides: the parameter
    # columns of the reduced blocks and of their solutions.
    P = ca.SX.sym("p")
    F = _F + ca.vertcat(0, P, 0, 0)
    rhs = ca.Function("small_rhs_p", [_Y, P], [F])
    jac = ca.Function("small_jac_p", [_Y, P], [ca.jacobian(F, _Y).nz[:], ca.jacobian(F, P)])
    bc = (np.vstack([_BC[0], [0, 1, 0, 0]]), np.vstack([_BC[1], np.zeros(4)]),
          np.zeros((5, 1)), np.append(_BC[3], 0.2))

    def solver(linear):
        def fjac(_t, y, p):
            nz, dp = jac(y, p[0])
            return np.asarray(nz), np.asarray(dp).reshape(4, 1, -1)

        return GaussCollocation(lambda _t, y, p: np.asarray(rhs(y, p[0])), fjac, bc, stages=5,
                                jac_sparsity=(_ROWS, _COLS),
                                linear_rows=constant_jacobian_rows(F, _Y, [P]) if linear else None)

    plain, fast = (solver(linear).solve(np.linspace(0.0, 1.5, 7), _guess, [0.0], tol=1e-8)
                   for linear in (False, True))
    assert solver(True)._elim is not None
    assert plain.converged and fast.converged and fast.meshes == plain.meshes
    np.testing.assert_allclose(fast.values, plain.values, rtol=0, atol=1e-11)
    np.testing.assert_allclose(fast.p, plain.p, rtol=0, atol=1e-11)


def test_keyed_functions_load_from_the_cache_without_being_built(tmp_path, monkeypatch):
    import controllers.optimal._bvp as bvp

    if shutil.which("gcc") is None:
        pytest.skip("no C compiler")
    monkeypatch.setenv(bvp.JIT_CACHE_ENV, str(tmp_path))
    calls = []

    def build():
        calls.append(1)
        x = ca.SX.sym("x", 2)
        return {"double": ca.Function("keyed_double", [x], [2 * x])}

    first = bvp.jit_functions({"double": "keyed_double"}, "key 1", build)
    assert calls == [1] and bvp.JIT_SOURCE["keyed_double"] == "compiled"
    again = bvp.jit_functions({"double": "keyed_double"}, "key 1", build)
    assert calls == [1] and bvp.JIT_SOURCE["keyed_double"] == "cached"
    np.testing.assert_array_equal(np.asarray(again["double"]([1.0, 2.0])).ravel(), [2.0, 4.0])
    np.testing.assert_array_equal(np.asarray(first["double"]([3.0, 1.0])).ravel(), [6.0, 2.0])
    bvp.jit_functions({"double": "keyed_double"}, "key 2", build)  # another key builds anew
    assert calls == [1, 1]
