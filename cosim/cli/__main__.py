"""``python -m cosim.cli``: the ``rotor-cosim`` command."""

import sys

from cosim.cli import main

sys.exit(main())
