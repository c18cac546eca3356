"""``python -m avis.cli``: the ``avis`` command."""

import sys

from avis.cli import main

sys.exit(main())
