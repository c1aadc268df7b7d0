"""``python -m host`` is the ``pendulum`` command."""

import sys

from host.bench import main

sys.exit(main())
