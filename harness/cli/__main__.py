"""``python -m steer_sil.harness.cli``: the ``steer-sil`` command."""

import sys

from steer_sil.harness.cli.console import main

sys.exit(main())
