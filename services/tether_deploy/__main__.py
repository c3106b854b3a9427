"""``python -m tether_deploy``: the same as ``deploy/tether-deploy``."""

import sys

from tether_deploy.cli import main

sys.exit(main())
