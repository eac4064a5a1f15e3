"""``python -m scmp_sim.cli`` is the ``scmp-sim`` command."""

import sys

from scmp_sim.cli import main

sys.exit(main())
