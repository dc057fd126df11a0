"""`python -m uavjax.export`: command-line entry point; the code is uavjax/deploy/export.py."""

import sys

from uavjax.deploy.export import main

if __name__ == "__main__":
    sys.exit(main())
