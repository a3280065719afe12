"""``tvlqr-rig``: the encoder-only swing-up controller for a rig (:mod:`.controller`)."""

from controllers.tracking.rig.controller import *  # noqa: F401,F403
from controllers.tracking.rig.controller import __all__  # noqa: F401
