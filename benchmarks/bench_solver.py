"""Timing of the swing-up solvers at t_f = 2.2 s, all measured in this one run.

(f) the default ``solve(2.2)``: the cheapest extremal over the windings, from
    the shipped extremal library (what ``dip-swingup solve`` runs);
(a) our pipeline for the paper's end state, exactly what the documented fast path
    ``solve(2.2, winding=(1, 1), starts=("inversion",), direct_seed=False)`` does:
    inversion-based guess (Gauss collocation) -> least-squares costates
    (fit_costate) -> indirect Gauss-Legendre collocation with the exact CasADi
    Jacobian, to residual 1e-6;
(e) the same pipeline with the 50-interval direct seed in between
    (``solve(2.2, winding=(1, 1), starts=("inversion",), coarse_intervals=50)``);
(b) the bvp4c-like baseline: the same TPBVP from the 50-interval direct seed,
    solve_bvp with its default finite-difference Jacobian (indirect step only;
    from the inversion guess itself it does not converge);
(d) the same with solve_bvp and the exact CasADi Jacobians (indirect step only);
(c) the direct Hermite-Simpson cross-check with 200 intervals from the
    inversion-based guess, as shipped (its NLP expanded to scalar expressions);
(g) the same NLP in CasADi's matrix (MX) form, as it was shipped when the fast path's
    goal of 0.1 of (c) was set.

Problem construction (CasADi functions and their JIT compilation, the NLPs,
sparsity patterns) is done once per process; its cost is printed separately
(the first call of (a), and the JIT compile times within it), then every
variant is timed warm, interleaved repeat by repeat so that a change in the
machine's load hits all of them alike. No results are cached between timed
runs. Prints the median of ``--repeats`` runs, the load average, and ratios; the
goals of the fast path (a): at most 20 ms warm, and at most 0.1 of the
200-interval direct solve timed in the same run, printed against both (c) and (g)
(the goal was set when (g) was the shipped form; (c) takes about 0.6 of its time);
the default solve (f) against (c) beside it. ``--variants a,c,f`` times only those
(the solve_bvp baselines (b) and (d) take most of a full run).

With ``--fresh``, instead: the default ``solve(tf)`` in a fresh process for
every t_f of ``--tf-min``..``--tf-max`` (step ``--tf-step``), printing its
``solve_seconds`` (wall time, which includes building the problem: loading or
compiling the CasADi functions, loading the library), the CPU time of the
process over the solve (all its threads: numpy's BLAS may use both cores, so it
can exceed the wall time), the import time before it, and J per winding.

    .venv/bin/python benchmarks/bench_solver.py [--repeats 7] [--variants a,c,f]
    .venv/bin/python benchmarks/bench_solver.py --fresh [--tf-min 1.5 --tf-max 6 --tf-step 0.25]
    .venv/bin/python benchmarks/bench_solver.py --fresh --tf-min 1.5 --tf-max 6 --tf-step 0.025
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

import numpy as np

from controllers.errors import SolverDidNotConverge
from controllers.optimal.direct import DirectCollocation, solve_direct
from controllers.optimal.indirect import solve_indirect
from controllers.optimal.inversion import solve_inversion
from controllers.optimal.jit import jit_builds
from controllers.optimal.swingup import solve
from dip_env.model import PendulumParams

TF = 2.2
#: The fast path's goals: wall time (s) and fraction of the 200-interval direct solve.
FAST_PATH_SECONDS, FAST_PATH_RATIO = 0.020, 0.1
VARIANTS = ("f", "a", "e", "b", "d", "c", "g")


def _interleaved(variants, repeats):
    """Median wall time (s) and last result of every variant, run in turn ``repeats`` times."""
    times = {name: [] for name in variants}
    results = {}
    for _ in range(repeats):
        for name, fn in variants.items():
            t0 = time.perf_counter()
            try:
                results[name] = fn()
            except SolverDidNotConverge as exc:
                results[name] = exc
            times[name].append(time.perf_counter() - t0)
    return {name: statistics.median(ts) for name, ts in times.items()}, results


_FRESH = """
import json, sys, time
t0 = time.perf_counter()
from controllers.optimal.swingup import solve
from controllers.optimal.jit import jit_builds
imported = time.perf_counter() - t0
cpu0 = time.process_time()
r = solve(float(sys.argv[1]))
cpu = time.process_time() - cpu0
print(json.dumps({"import_seconds": imported, "solve_seconds": r.settings["solve_seconds"],
                  "cpu_seconds": cpu,
                  "J": r.cost, "winding": r.extra["winding"], "windings": r.extra["windings"],
                  "jit": {k: list(v) for k, v in jit_builds().items()}}))
"""


def fresh(tfs):
    """The default solve in a fresh process per t_f; prints one line each and the worst."""
    worst = worst_cpu = 0.0
    for tf in tfs:
        out = subprocess.run([sys.executable, "-c", _FRESH, repr(float(tf))], check=True,
                             capture_output=True, text=True)
        row = json.loads(out.stdout.strip().splitlines()[-1])
        worst = max(worst, row["solve_seconds"])
        worst_cpu = max(worst_cpu, row["cpu_seconds"])
        per = ", ".join(f"{k}: {v['J']:.4f}" if "J" in v else f"{k}: failed"
                        for k, v in row["windings"].items())
        jit = ", ".join(f"{k} {s} {t:.3f} s" for k, (s, t) in row["jit"].items())
        print(f"t_f = {tf:6.3f} s: solve_seconds {row['solve_seconds']:.3f} (CPU "
              f"{row['cpu_seconds']:.3f} s; import "
              f"{row['import_seconds']:.2f} s before it), J* = {row['J']:.4f} winding "
              f"{row['winding']} [{per}] [{jit}]", flush=True)
    load = os.getloadavg()
    print(f"largest solve_seconds {worst:.3f} s (target <= 1 s: "
          f"{'met' if worst <= 1.0 else 'NOT met'}), largest CPU time {worst_cpu:.3f} s; "
          f"load average {load[0]:.2f} {load[1]:.2f} "
          f"{load[2]:.2f} on {os.cpu_count()} CPUs")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--variants", default=",".join(VARIANTS),
                        help="which variants to time, comma-separated (a and c always)")
    parser.add_argument("--fresh", action="store_true",
                        help="time the default solve in a fresh process per t_f instead")
    parser.add_argument("--tf-min", type=float, default=1.5)
    parser.add_argument("--tf-max", type=float, default=6.0)
    parser.add_argument("--tf-step", type=float, default=0.25)
    args = parser.parse_args(argv)
    if args.fresh:
        n = int(round((args.tf_max - args.tf_min) / args.tf_step))
        fresh(np.round(args.tf_min + args.tf_step * np.arange(n + 1), 10))
        return
    params = PendulumParams()
    t0 = time.perf_counter()
    solve(TF, params, winding=(1, 1), starts=("inversion",), direct_seed=False)
    print(f"first call of (a) in this process (builds the CasADi functions): "
          f"{time.perf_counter() - t0:.3f} s, of which loading or compiling them "
          + ", ".join(f"{k} {how} {v:.3f} s" for k, (how, v) in jit_builds().items())
          + (" (none: no compiler or disabled)" if not jit_builds() else ""))
    # Warm-up: builds and caches every CasADi function and NLP used below.
    inversion = solve_inversion(TF, params)
    seed = solve_direct(TF, params, guess=inversion, n_intervals=50)
    solve_direct(TF, params, guess=inversion, n_intervals=200)
    matrix_form = DirectCollocation(params, 200, expand=False)
    solve(TF, params, winding=(1, 1), starts=("inversion",), coarse_intervals=50)
    solve(TF, params)

    chosen = set(args.variants.split(",")) | {"a", "c"}
    unknown = chosen - set(VARIANTS)
    if unknown:
        parser.error(f"unknown variants {sorted(unknown)}; known: {','.join(VARIANTS)}")
    variants = {
        "f": lambda: solve(TF, params),
        "a": lambda: solve(TF, params, winding=(1, 1), starts=("inversion",), direct_seed=False),
        "e": lambda: solve(TF, params, winding=(1, 1), starts=("inversion",),
                           coarse_intervals=50),
        "b": lambda: solve_indirect(seed, solver="scipy", exact_jacobian=False),
        "d": lambda: solve_indirect(seed, solver="scipy"),
        "c": lambda: solve_direct(TF, params, guess=inversion, n_intervals=200),
        "g": lambda: matrix_form.solve(TF, guess=inversion),
    }
    variants = {k: v for k, v in variants.items() if k in chosen}
    med, res = _interleaved(variants, args.repeats)
    load = os.getloadavg()
    print(f"median of {args.repeats} interleaved repeats; load average "
          f"{load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} CPUs")
    ms = {k: 1e3 * v for k, v in med.items()}
    if "f" in res:
        best = res["f"]
        print(f"(f) default solve, best over windings from the library: {ms['f']:.1f} ms  "
              f"J = {best.cost:.7f}, winding {best.extra['winding']} ("
              + ", ".join(f"{k}: {v['J']:.7f}" for k, v in best.extra["windings"].items()
                          if "J" in v) + ")")
    opt = res["a"]
    print(f"(a) pipeline (inversion + least-squares costates + indirect collocation): "
          f"{ms['a']:.1f} ms  J = {opt.cost:.7f}, residual {opt.max_residual:.1e}, "
          f"{opt.settings['intervals']} intervals x {opt.settings['stages']} Gauss points, "
          f"{opt.settings['newton_iterations']} Newton steps, "
          f"{opt.settings['jacobian_evaluations']} Jacobians")
    if "e" in res:
        print(f"(e) pipeline with the 50-interval direct seed: {ms['e']:.1f} ms  "
              f"J = {res['e'].cost:.7f}")
    if "b" in res:
        if isinstance(res["b"], SolverDidNotConverge):
            print(f"(b) solve_bvp with finite-difference Jacobian FAILED: {res['b']}")
        else:
            print(f"(b) solve_bvp, finite-difference Jacobian, direct seed (indirect only): "
                  f"{ms['b']:.1f} ms  J = {res['b'].cost:.6f}")
    if "d" in res:
        print(f"(d) solve_bvp, exact CasADi Jacobian, direct seed (indirect only): "
              f"{ms['d']:.1f} ms  J = {res['d'].cost:.6f}, {res['d'].t.size} nodes")
    print(f"(c) direct Hermite-Simpson, 200 intervals, IPOPT: {ms['c']:.1f} ms  "
          f"J = {res['c'].cost:.6f}")
    if "g" in res:
        print(f"(g) the same in CasADi's MX form (not expanded): {ms['g']:.1f} ms  "
              f"J = {res['g'].cost:.6f}; (c)/(g) = {med['c'] / med['g']:.2f}")
    t_a, t_c = med["a"], med["c"]

    def met(ok):
        return "met" if ok else "NOT met"

    print(f"fast path (a) against the direct solve (c): {ms['a']:.1f} ms / {ms['c']:.1f} ms = "
          f"{t_a / t_c:.3f}; goals: (a) <= {1e3 * FAST_PATH_SECONDS:.0f} ms "
          f"{met(t_a <= FAST_PATH_SECONDS)}, (a)/(c) <= {FAST_PATH_RATIO:g} "
          f"{met(t_a <= FAST_PATH_RATIO * t_c)}"
          + (f", (a)/(g) <= {FAST_PATH_RATIO:g} {met(t_a <= FAST_PATH_RATIO * med['g'])} "
             f"(g: the direct solve as it was when the goal was set)" if "g" in med else ""))
    if "f" in med:
        print(f"default solve (f) against (c): {ms['f']:.1f} ms / {ms['c']:.1f} ms = "
              f"{med['f'] / t_c:.3f}")
    others = [f"({k})/(c) = {med[k] / t_c:.2f}" for k in ("e",) if k in med]
    others += [f"({k})/(a) = {med[k] / t_a:.2f}" for k in ("b", "d")
               if k in med and not isinstance(res[k], SolverDidNotConverge)]
    if others:
        print("other ratios: " + ", ".join(others))
    print(f"earlier targets: (a) <= 1 s {met(t_a <= 1.0)}; (a) <= (c)/3 {met(t_a <= t_c / 3)}"
          + (f"; (f) <= 1 s {met(med['f'] <= 1.0)}" if "f" in med else ""))


if __name__ == "__main__":
    main()
