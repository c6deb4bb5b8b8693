"""``python -m maskmvs_ros`` runs the ``maskmvs`` CLI."""

import sys

from maskmvs_ros.cli.main import main

sys.exit(main())
