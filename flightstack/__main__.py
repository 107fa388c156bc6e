"""`python -m flightstack` runs the flightstack command line."""

import sys

from flightstack.cli import main

sys.exit(main())
