"""``python -m elasticgl``: the same as the ``elasticgl`` command."""

import sys

from elasticgl.apps.cli import main

sys.exit(main())
