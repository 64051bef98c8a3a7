"""``python -m app.cli`` runs the console script."""

import sys

from app.cli import main

if __name__ == "__main__":  # a spawned worker (the service's sweep pool) imports this module as __mp_main__
    sys.exit(main())
