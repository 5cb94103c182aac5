"""``python -m leader_cli``: the ``leader`` command."""

import sys

from leader_cli.main import main

sys.exit(main())
