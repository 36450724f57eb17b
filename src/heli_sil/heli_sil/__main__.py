"""``python -m heli_sil``: the ``heli-sil`` command."""

import sys

from heli_sil.cli import main

sys.exit(main())
