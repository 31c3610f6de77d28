"""The parts of `benchmarks/device_run.py`, the prepared script for a GPU machine.

inference: the bundled model's speed and CPU parity per precision and memory format;
stretch: a training stretch of the long run on CUDA; reference: the CPU reference flows;
outputs: the time budget and atomic outputs; report: report.json / report.md;
yaml_compat: the YAML subset the configs need, where PyYAML is missing.
Nothing here imports rclpy, rosbags, mcap, openvino or tensorboard (tests/test_device_run.py).
"""
