"""`python -m uavjax.bound`: command-line entry point; the code is uavjax/evaluation/bound.py."""

import sys

from uavjax.evaluation.bound import main

if __name__ == "__main__":
    sys.exit(main())
