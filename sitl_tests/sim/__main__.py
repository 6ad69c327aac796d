"""``python -m sitl_tests.sim``: run the simulated autopilot (see ``sitl_tests.sim.server``)."""

import sys

from sitl_tests.sim.server import main

sys.exit(main())
