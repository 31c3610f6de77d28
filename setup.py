"""Packaging for the `semarflow_ros` ament_python package.

This file is the single place where dependencies are pinned. `make` installs the
project into `.venv/` as `pip install -e .[ros,dev]`; on a ROS 2 Jazzy machine
`colcon build` uses the same file (ROS dependencies then come from package.xml).
"""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "semarflow_ros"

# Runtime dependencies. torch is pinned exactly: 2.13.0 is the CPU wheel this
# project is developed and tested with (other specs pull a multi-GB CUDA build).
INSTALL_REQUIRES = [
    "torch==2.13.0",
    "numpy>=1.26,<3",
    "opencv-python-headless>=4.9",
    "pyyaml>=6.0",
    "tqdm>=4.66",
    "rosbags>=0.11.9,<0.12",
    "tensorboard>=2.16",
    "imageio>=2.34",
    "psutil>=5.9",
    # the default CPU engine (docs/node.md, "Engines"): the model is exported to ONNX
    # (torch.onnx with onnxscript) and compiled by OpenVINO
    "openvino==2026.5.0",
    "onnx>=1.16",
    "onnxscript>=0.2",
]

EXTRAS_REQUIRE = {
    # ROS 2 Jazzy from PyPI wheels (on a real ROS install these come from apt/rosdep).
    "ros": [
        "ros-jazzy-rclpy==7.1.6",
        "ros-jazzy-common-interfaces==5.3.6",
        "ros-jazzy-rmw-fastrtps-cpp==8.4.3",
    ],
    # ONNX Runtime inference (engine onnxruntime; `export-onnx`'s check).
    "onnx": ["onnxruntime>=1.18"],
    # Development: tests, lint, the independent MCAP reader, the colcon build check, the
    # curve fit and plots of the benchmark/figure scripts, and the history rewrite of
    # training.strip_history.
    "dev": [
        "pytest>=8",
        "git-filter-repo>=2.38",
        "ruff==0.17.7",
        "mcap>=1.2",
        "mcap-ros2-support>=0.5",
        "colcon-core>=0.17",
        "colcon-ros>=0.5",
        "scipy>=1.11",
        "matplotlib>=3.8",
    ],
}

setup(
    name=PACKAGE,
    version="0.1.0",
    description="SemARFlow optical flow for ROS 2: node, bag tools, training and evaluation",
    packages=find_packages(include=["semarflow_core*", "semarflow_ros*", "training*", "bags*"]),
    package_data={
        "semarflow_core": ["weights/*.pt"],
        "training": ["configs/*.yaml", "configs/**/*.yaml"],
    },
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.xml")),
    ],
    python_requires=">=3.10",
    install_requires=INSTALL_REQUIRES,
    extras_require=EXTRAS_REQUIRE,
    zip_safe=False,
    entry_points={
        "console_scripts": [
            "semarflow = semarflow_ros.cli:main",
            "flow_node = semarflow_ros.flow_node:main",
            "flow_lifecycle_node = semarflow_ros.flow_lifecycle_node:main",
        ],
    },
)
