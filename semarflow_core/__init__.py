"""SemARFlow core library: network, inference, flow I/O, labels, metrics, boundaries.

Imports neither ROS nor the training or bag tools, so it can be used anywhere.
"""

import os

__version__ = "0.1.0"

# Idle OpenMP threads sleep instead of spinning, so on shared CPUs (robots running many
# nodes, CI machines) PyTorch's idle pool does not take the cores other processes need.
# This runs before torch is first imported by any of our modules (every entry point
# imports semarflow_core first); users may override it.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
