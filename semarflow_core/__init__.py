"""SemARFlow core library: network, inference, flow I/O, labels, metrics, boundaries.

Imports neither ROS nor the training or bag tools, so it can be used anywhere.
"""

import os

__version__ = "0.1.0"

# Idle OpenMP threads sleep instead of spinning. On shared CPUs (robots running many
# nodes, CI machines) the spinning threads of PyTorch's pool made inference and training
# 5-10x slower in our measurements. This runs before torch is first imported by any of
# our modules (every entry point imports semarflow_core first); users may override it.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
