"""`python -m uavjax.report`: command-line entry point; the code is uavjax/reporting/report.py."""

import sys

from uavjax.reporting.report import main

if __name__ == "__main__":
    sys.exit(main())
