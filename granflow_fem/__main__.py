"""`python -m granflow_fem`: the granflow command."""

import signal
import sys

from . import _interrupted_at_start_up

for _s in (signal.SIGINT, signal.SIGTERM):     # until main takes over: nothing computed yet
    signal.signal(_s, _interrupted_at_start_up)

from .app.main import main  # noqa: E402

sys.exit(main())
