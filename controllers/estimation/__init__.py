"""State and parameter estimation from what a rig measures.

* :mod:`controllers.estimation.kalman`: the ``Estimator`` protocol and the Kalman filter that
  gives rates from encoder readings;
* :mod:`controllers.estimation.identification`: least-squares identification of the lumped
  parameters from a recorded swing.
"""
