"""The minimum-effort swing-up: initial guesses, solvers, windings, the extremal library.

* :mod:`controllers.optimal.inversion`: Graichen's inversion-based feedforward (the paper's
  initial guess);
* :mod:`controllers.optimal.indirect`: the Pontryagin two-point boundary value problem and its
  collocation Newton solver (:mod:`~controllers.optimal._collocation`, :mod:`~controllers.optimal._bvp`);
* :mod:`controllers.optimal.direct`: the Hermite-Simpson direct transcription (CasADi + IPOPT),
  the cross-check;
* :mod:`controllers.optimal.swingup`: the pipeline (starts, refinement, the best extremal over
  windings, the sweep over t_f);
* :mod:`controllers.optimal.guesses`: guesses that need no library;
* :mod:`controllers.optimal.transfer`: a shipped pendulum's extremals carried over to another;
* :mod:`controllers.optimal.winding`: windings of the upright end state;
* :mod:`controllers.optimal.library`: stored extremals (reading and writing), and
  :mod:`controllers.optimal.library_build`, the offline search that builds them;
* :mod:`controllers.optimal.replan`: re-planning the rest of a swing-up from a measured state;
* :mod:`controllers.optimal.trajectory`: the trajectory result and its file format;
* :mod:`controllers.optimal.plots`: the paper's figures and J*(t_f).
"""
