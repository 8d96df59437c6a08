"""``python -m aerial_ftc.compile_core build``: compile the core's hot modules with Cython
(:mod:`aerial_ftc.core.native`; ``scripts/setup.sh`` runs it). ``status`` says which run
compiled."""

import sys

from aerial_ftc.core.native import main

if __name__ == "__main__":
    sys.exit(main())
