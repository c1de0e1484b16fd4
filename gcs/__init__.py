"""Ground station for remote fault-tolerant gimbal control over MAVLink."""

import os

# Every matrix here is tiny (at most a few dozen rows): OpenBLAS's worker threads only spin
# on them. One thread gives the same numbers and runs the virtual-clock loop about 1.4
# times faster (docs/benchmarks.md); a value set by the user wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

__version__ = "0.1.0"
