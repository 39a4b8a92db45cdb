"""``python -m stagedrone_jax``: the ``stagedrone`` command line."""

import sys

from stagedrone_jax.cli import main

sys.exit(main())
