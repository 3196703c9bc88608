"""``python -m tbps_teleop`` runs the ``teleop`` command."""

import sys

from tbps_teleop.cli import main

sys.exit(main())
