"""`python -m uavjax.select`: command-line entry point; the code is uavjax/evaluation/selection.py."""

import sys

from uavjax.evaluation.selection import main

if __name__ == "__main__":
    sys.exit(main())
