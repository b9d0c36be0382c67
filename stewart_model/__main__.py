"""``python -m stewart``: the ``stewart`` command (:func:`stewart.cli.app`)."""

import sys

from stewart.cli import main

sys.exit(main())
