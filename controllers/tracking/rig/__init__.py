"""``tvlqr-rig``: the encoder-only swing-up controller for a rig.

* :mod:`.settings`: :class:`RigSettings`, every lever of the controller, checked; the values
  tuned for a shipped pendulum are ``controllers/tuned/<pendulum>/rig.yaml``;
* :mod:`.actuator`: the delay and the motor's first-order lag as the controller models them,
  and the dither's command through the lag;
* :mod:`.balance`: the balance after t_f designed with the delay and the lag, and the delay
  identified after the catch;
* :mod:`.controller`: :class:`RigController`.
"""

from controllers.tracking.rig.actuator import Dither, FirstOrderLag, actuator_forces, dither_command
from controllers.tracking.rig.balance import CatchBalance
from controllers.tracking.rig.controller import RigController
from controllers.tracking.rig.settings import (BalanceSettings, DitherSettings,
                                               EstimationSettings, FrictionSettings,
                                               ReplanSettings, RigSettings)

__all__ = ["RigController", "RigSettings", "ReplanSettings", "EstimationSettings",
           "FrictionSettings", "BalanceSettings", "DitherSettings", "CatchBalance",
           "actuator_forces", "FirstOrderLag", "dither_command", "Dither"]
