"""`python -m furuta_gym.sysid ...`: the same as `furuta-gym sysid ...`."""

import sys

from ..cli import main

sys.exit(main(["sysid", *sys.argv[1:]]))
