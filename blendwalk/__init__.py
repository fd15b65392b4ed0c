"""blendwalk: plan humanlike actions for Dynamixel humanoids, dry-run them on a simulated bus, review the logs."""

import os

# The planner's matrices are small: BLAS threads would only wake up and spin on the other core (on the 2-core
# project machine that slowed an action plan by about 10 %). Set before NumPy is first imported; an explicit
# setting in the environment wins.
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

# MuJoCo (the physics twin) picks its OpenGL backend when it is first imported: without a display, the videos
# render offscreen with OSMesa (Debian's libosmesa6), unless the environment chose another.
if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "osmesa")

__version__ = "0.1.0"

__all__ = ["__version__"]
