"""The ROS-free core of the UAV formation (numpy, SciPy and PyYAML only, never rclpy)."""

import os as _os

# One BLAS thread (as scripts/env.sh sets it), when this is imported before numpy: the matrices are small
# and OpenBLAS's threads cost more than they give on cores a flight shares (docs/design.md, "Speed: the levers")
_os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
