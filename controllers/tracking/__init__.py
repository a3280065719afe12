"""Feedback that tracks a swing-up and balances the pendulum upright.

* :mod:`controllers.tracking.lqr`: the balance LQR;
* :mod:`controllers.tracking.tvlqr`: time-varying LQR tracking of a reference, handing over to
  the balance;
* :mod:`controllers.tracking.adaptive`: TVLQR that identifies the pendulum during the swing and
  re-plans the rest for it;
* :mod:`controllers.tracking.rig`: the encoder-only controller for a rig.
"""
