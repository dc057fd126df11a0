"""`python -m uavjax.evaluate`: command-line entry point; the code is uavjax/evaluation/evaluate.py."""

import sys

from uavjax.evaluation.evaluate import main

if __name__ == "__main__":
    sys.exit(main())
