"""``python -m p3dof``: the command line."""

import sys

from .cli import main

sys.exit(main())
