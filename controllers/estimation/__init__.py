"""State and parameter estimation from what a rig measures.

* :mod:`controllers.estimation.kalman`: the ``Estimator`` protocol and the Kalman filter that
  gives rates from encoder readings;
* :mod:`controllers.estimation.disturbance`: that filter extended by the disturbances on the
  cart and the links (a disturbance observer);
* :mod:`controllers.estimation.smoothing`: states from a recorded encoder trace by a centred
  Savitzky-Golay filter, for offline identification;
* :mod:`controllers.estimation.identification`: least-squares identification of the lumped
  parameters from a recorded swing;
* :mod:`controllers.estimation.latency`: the actuator's latency from identifications of one
  record with different delays.
"""
