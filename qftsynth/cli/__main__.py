"""``python -m qftsynth.cli``: the same as the ``qftsynth`` command."""

import sys

from .main import main

sys.exit(main())
