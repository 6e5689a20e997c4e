"""``python -m simview`` runs the CLI."""

import sys

from simview.cli.main import main

sys.exit(main())
