"""``python -m teleop`` runs the ``teleop`` command."""

import sys

from teleop.cli import main

sys.exit(main())
