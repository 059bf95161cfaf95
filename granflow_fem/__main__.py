"""`python -m granflow_fem`: the granflow command."""

import sys

from .cli import main

sys.exit(main())
