"""``python -m elasticgl``: the same as the ``elasticgl`` command."""

import sys

from .cli import main

sys.exit(main())
