"""``python -m dip_swingup``: the same as the ``dip-swingup`` command."""

import sys

from dip_swingup.cli import main

sys.exit(main())
