"""``python -m swarmnav``: the same as the ``swarmnav`` command."""
import sys

from swarmnav.cli import main

sys.exit(main())
