"""`python -m uavjax.fly_c_engine`: command-line entry point; the code is uavjax/deploy/fly_c_engine.py."""

import sys

from uavjax.deploy.fly_c_engine import main

if __name__ == "__main__":
    sys.exit(main())
