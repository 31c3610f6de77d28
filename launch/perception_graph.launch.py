"""A perception graph: camera -> segmentation -> flow_node (for ROS 2 Jazzy installs).

    ros2 launch semarflow_ros perception_graph.launch.py bag:=/path/to/out/sample_drive
    ros2 launch semarflow_ros perception_graph.launch.py bag:=... namespace:=/front rate:=0.5

Without ROS's launch packages (a pip install) the same file runs with
    python -m semarflow_ros.launch_lite launch/perception_graph.launch.py bag:=out/sample_drive

Three processes, the roles a driving stack has:
  camera        any sensor_msgs/Image publisher; here `semarflow play` of the bag's
                camera topic (the sample drive of `make demo`: /camera/image_raw)
  segmentation  any node publishing label maps stamped like the camera images; here
                `semarflow play` of the same bag's /camera/semantic
  flow_node     in `namespace`, parameters from `params_file`, its relative `image` and
                `semantic` remapped to the two topics; outputs <namespace>/flow,
                flow_color, motion_boundary, occlusion and /diagnostics

Every process gets FASTRTPS_DEFAULT_PROFILES_FILE (the shipped large-image Fast DDS
profile unless the variable is set already), which camera-sized images need on every
participant (docs/node.md, "Large images over DDS"). docs/node.md, "A perception graph",
shows how to put a real camera driver and segmentation node in their place.
"""

import os
import shutil
import sys


def generate_launch_description():
    """The launch description `ros2 launch` calls (launch packages imported here)."""
    from ament_index_python.packages import get_package_prefix, get_package_share_directory
    from launch.actions import DeclareLaunchArgument, ExecuteProcess, SetEnvironmentVariable
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node

    from launch import LaunchDescription

    share = get_package_share_directory("semarflow_ros")
    # `semarflow` is installed next to flow_node (lib/semarflow_ros/, what `ros2 run`
    # finds) by colcon, next to the Python that runs this (a virtual environment's bin/,
    # on PATH or not) by pip
    semarflow = shutil.which("semarflow", path=os.pathsep.join(
        [os.path.dirname(sys.executable), os.environ.get("PATH", "")])) or os.path.join(
        get_package_prefix("semarflow_ros"), "lib", "semarflow_ros", "semarflow")
    profile = os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE") or os.path.join(
        share, "config", "fastdds_large_images.xml")
    bag = LaunchConfiguration("bag")
    camera_topic = LaunchConfiguration("camera_topic")
    semantic_topic = LaunchConfiguration("semantic_topic")
    rate = LaunchConfiguration("rate")
    args = [
        DeclareLaunchArgument("bag", description="rosbag2 bag with camera images and label "
                                                 "maps (e.g. out/sample_drive of make demo)"),
        DeclareLaunchArgument("namespace", default_value="/front",
                              description="namespace of flow_node and its outputs"),
        DeclareLaunchArgument("camera_topic", default_value="/camera/image_raw",
                              description="camera images (sensor_msgs/Image)"),
        DeclareLaunchArgument("semantic_topic", default_value="/camera/semantic",
                              description="label maps (sensor_msgs/Image mono8, trainIds)"),
        DeclareLaunchArgument("params_file",
                              default_value=os.path.join(share, "config", "flow_node.yaml"),
                              description="ROS 2 parameter file for flow_node"),
        DeclareLaunchArgument("rate", default_value="1.0", description="playback speed"),
        DeclareLaunchArgument("dds_profile", default_value=profile,
                              description="Fast DDS profile exported for every process"),
    ]
    env = SetEnvironmentVariable("FASTRTPS_DEFAULT_PROFILES_FILE",
                                 LaunchConfiguration("dds_profile"))
    flow = Node(
        package="semarflow_ros",
        executable="flow_node",
        name="flow_node",
        namespace=LaunchConfiguration("namespace"),
        parameters=[LaunchConfiguration("params_file")],
        remappings=[("image", camera_topic), ("semantic", semantic_topic)],
        output="screen",
    )
    # the players start once flow_node subscribes (its model loaded), then give DDS a
    # second to finish matching both ends, so no frame is lost: a publisher that sees the
    # subscriber can still send before the subscriber has matched it
    camera = ExecuteProcess(
        name="camera", output="screen",
        cmd=[semarflow, "play", bag, "--topics", camera_topic, "--rate", rate,
             "--wait-for-subscribers", "300", "--delay", "1.0"])
    segmentation = ExecuteProcess(
        name="segmentation", output="screen",
        cmd=[semarflow, "play", bag, "--topics", semantic_topic, "--rate", rate,
             "--wait-for-subscribers", "300", "--delay", "1.0"])
    return LaunchDescription([*args, env, flow, camera, segmentation])
