"""``python -m rad_envs`` runs the ``rad-envs`` command."""

import sys

from rad_envs.cli import main

sys.exit(main())
