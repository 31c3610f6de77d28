"""SemARFlow core library: network, inference, flow I/O, labels, metrics, boundaries.

Imports neither ROS nor the training or bag tools, so it can be used anywhere.
"""

__version__ = "0.1.0"
