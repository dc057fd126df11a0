"""`python -m uavjax.pd_baseline`: command-line entry point; the code is uavjax/evaluation/pd_tuning.py."""

import sys

from uavjax.evaluation.pd_tuning import main

if __name__ == "__main__":
    sys.exit(main())
