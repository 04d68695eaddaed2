"""Imported once by the local backend's fork server, before it forks any worker.

Importing it loads the simulation modules and matplotlib (workers draw the plots too), and runs
the closed loop's compiled kernels for two control periods (from numba's on-disk cache, or
compiling them once), then closes the simulator, so the MuJoCo callbacks are uninstalled
again. Workers forked from the server start with everything loaded and install their own
callbacks when their first simulator opens.
"""

import matplotlib

from pneumarm.study.execute import warm_up

matplotlib.use("Agg")
import matplotlib.pyplot  # noqa: E402,F401

warm_up("single_axis")
