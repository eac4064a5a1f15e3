"""``python -m scmp_sim`` is the ``scmp-sim`` command."""

import sys

from scmp_sim.cli import main

sys.exit(main())
