"""``python -m p3dof``: the command line."""

import sys

from p3dof.cli import main

sys.exit(main())
