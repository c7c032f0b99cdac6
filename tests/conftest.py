"""Settings for the whole test session, applied before any test module imports tapdem."""

import os

# libgomp reads this once, when the core's extension is loaded. Its default lets a waiting thread
# spin; on a shared machine a spinning thread can take the core from the one it waits for, and a
# two-thread step then takes milliseconds (tests/test_threads.py). Passive waiting changes no
# result, only how threads wait at a barrier.
os.environ.setdefault("OMP_WAIT_POLICY", "passive")
