"""``python -m mmctl.cli``: the ``mmctl`` console script."""

import sys

from mmctl.cli import main

sys.exit(main())
