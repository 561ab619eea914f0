"""``python -m ccl_opt``: the ccl-opt command line (see :mod:`ccl_opt.cli`)."""

import sys

from ccl_opt.cli import main

sys.exit(main())
