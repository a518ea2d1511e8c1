"""``python -m p3dof.cli``."""

import sys

from . import main

sys.exit(main())
