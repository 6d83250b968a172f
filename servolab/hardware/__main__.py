"""``python -m servolab.hardware emulate|run ...`` (the same as ``servolab emulate|run``)."""

import sys

from servolab.hardware.commands import main

sys.exit(main())
