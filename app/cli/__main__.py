"""``python -m app.cli`` runs the console script."""

import sys

from app.cli import main

sys.exit(main())
