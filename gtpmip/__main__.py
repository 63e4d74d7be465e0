"""``python -m gtpmip``: the ``gtpmip`` command line."""

import sys

from gtpmip.cli.main import main

sys.exit(main())
