"""`python -m granflow_fem`: the granflow command."""

import sys

from .app.cli import main

sys.exit(main())
