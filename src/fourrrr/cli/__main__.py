"""``python -m fourrrr.cli``: the ``fourrrr`` command."""

import sys

from fourrrr.cli.parser import main

sys.exit(main())
