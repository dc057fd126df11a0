"""`python -m uavjax.select`: command-line entry point; the code is uavjax/evaluation/selection.py."""

import sys

from uavjax import cli

# the code is imported when run: a Ctrl-C during its imports is then one line and exit code 130
main = cli.entry("uavjax.evaluation.selection")

if __name__ == "__main__":
    sys.exit(main())
