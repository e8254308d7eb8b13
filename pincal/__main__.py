"""``python -m pincal``: the command line (:func:`pincal.cli.main`).

The process ends with ``os._exit`` once the command has returned and its output is flushed:
every file is written and closed and every helper process joined by then, and tearing the
interpreter down (SciPy, Pinocchio, OpenCV) took another 0.1 s of a one-second command."""

import os
import sys

from .cli import main

code = main()
sys.stdout.flush()
sys.stderr.flush()
os._exit(code)
