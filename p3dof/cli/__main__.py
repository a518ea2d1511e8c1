"""``python -m p3dof.cli``."""

import sys

from p3dof.cli import main

sys.exit(main())
