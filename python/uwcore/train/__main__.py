"""``python -m uwcore.train <command> ...``: see :mod:`uwcore.train.cli`."""

import sys

from uwcore.train.cli import main

sys.exit(main())
