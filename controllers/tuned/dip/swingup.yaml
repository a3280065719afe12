tuned_on: >-
  the DIP's extremal library (controllers/optimal/extremals/dip.npz): its converged indirect
  meshes have 32-42 intervals per second of t_f; the solve times of benchmarks/bench_solver.py
  over t_f = 1.5-6 s
command: python benchmarks/bench_solver.py --fresh
why: >-
  The library start refines a stored extremal on about as many intervals as its converged
  mesh has (a coarser start costs 2-3 times the Newton iterations, and mesh refinements on
  top); from a guess this close Newton converges in a few iterations or not at all, so 20
  bound what a failure costs; its direct fallback starts at 200 intervals, close enough for
  the indirect solver at every t_f of the library. The "delayed" start solves 2.5 s and
  starts it late for any longer t_f (waiting while hanging is free). The longest cold t_f is
  the library's range, 1.5-6 s, over which the cold starts were run to build it.
values:
  delay_from_tf: 2.5
  longest_cold_tf: 6.0
  library_intervals_per_second: 34
  library_newton_iterations: 20
  direct_fallback_intervals: 200
