"""Timing of the swing-up solvers at t_f = 2.2 s, all measured in this one run.

(a) our pipeline, exactly what ``solve(2.2, starts=("inversion",),
    coarse_intervals=50)`` does: inversion-based guess (Gauss collocation)
    -> 50-interval direct seed (costates from its multipliers) -> indirect
    Gauss-Legendre collocation with the exact CasADi Jacobian, to residual 1e-6;
(b) the bvp4c-like baseline: the same TPBVP from the same seed, solve_bvp with
    its default finite-difference Jacobian (indirect step only);
(d) the same with solve_bvp and the exact CasADi Jacobians (the previous
    default indirect step; indirect step only);
(c) the direct Hermite-Simpson cross-check with 200 intervals from the
    inversion-based guess.

Problem construction (CasADi functions, the NLPs, sparsity patterns) is done
once per process; its cost is printed separately (the first call of (a)), then
every variant is timed warm. No results are cached between timed runs. Prints
the median of ``--repeats`` runs and ratios.

    /work/venv/bin/python benchmarks/bench_solver.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import time

from controllers._bvp import SolverDidNotConverge
from controllers.direct import solve_direct
from controllers.indirect import solve_indirect
from controllers.inversion import solve_inversion
from controllers.swingup import solve
from dip_env.model import PendulumParams

TF = 2.2


def _time(fn, repeats):
    times, result = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), result


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    params = PendulumParams()
    t0 = time.perf_counter()
    solve(TF, params, starts=("inversion",), coarse_intervals=50)
    print(f"first call of (a) in this process (builds the CasADi functions and NLP): "
          f"{time.perf_counter() - t0:.3f} s")
    # Warm-up: builds and caches every CasADi function and NLP used below.
    inversion = solve_inversion(TF, params)
    seed = solve_direct(TF, params, guess=inversion, n_intervals=50)
    solve_direct(TF, params, guess=inversion, n_intervals=200)
    solve(TF, params, starts=("inversion",), coarse_intervals=50)

    t_a, opt = _time(lambda: solve(TF, params, starts=("inversion",), coarse_intervals=50),
                     args.repeats)
    print(f"(a) pipeline (inversion + 50-interval seed + indirect collocation): "
          f"{t_a:.3f} s  J = {opt.cost:.7f}, residual {opt.max_residual:.1e}, "
          f"{opt.settings['intervals']} intervals x {opt.settings['stages']} Gauss points")
    try:
        t_b, base = _time(lambda: solve_indirect(seed, solver="scipy", exact_jacobian=False),
                          args.repeats)
        print(f"(b) solve_bvp, finite-difference Jacobian, same seed (indirect only): "
              f"{t_b:.3f} s  J = {base.cost:.6f}")
    except SolverDidNotConverge as exc:
        t_b = None
        print(f"(b) solve_bvp with finite-difference Jacobian FAILED: {exc}")
    t_d, exact = _time(lambda: solve_indirect(seed, solver="scipy"), args.repeats)
    print(f"(d) solve_bvp, exact CasADi Jacobian, same seed (indirect only): "
          f"{t_d:.3f} s  J = {exact.cost:.6f}, {exact.t.size} nodes")
    t_c, direct = _time(lambda: solve_direct(TF, params, guess=inversion, n_intervals=200),
                        args.repeats)
    print(f"(c) direct Hermite-Simpson, 200 intervals, IPOPT: {t_c:.3f} s  J = {direct.cost:.6f}")
    print("ratios: (a)/(c) = {:.2f}".format(t_a / t_c)
          + ("" if t_b is None else ", (b)/(a) = {:.2f}".format(t_b / t_a))
          + ", (d)/(a) = {:.2f}".format(t_d / t_a))
    print(f"targets: (a) <= 1 s: {'met' if t_a <= 1.0 else 'NOT met'}; "
          f"(a) <= (c)/3: {'met' if t_a <= t_c / 3 else 'NOT met'}")


if __name__ == "__main__":
    main()
