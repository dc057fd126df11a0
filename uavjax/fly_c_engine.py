"""`python -m uavjax.fly_c_engine`: command-line entry point; the code is uavjax/deploy/fly_c_engine.py."""

import sys

from uavjax import cli

# the code is imported when run: a Ctrl-C during its imports is then one line and exit code 130
main = cli.entry("uavjax.deploy.fly_c_engine")

if __name__ == "__main__":
    sys.exit(main())
