"""Launch the SemARFlow flow node with its parameter file (for ROS 2 Jazzy installs).

    ros2 launch semarflow_ros flow_node.launch.py
    ros2 launch semarflow_ros flow_node.launch.py namespace:=/front \\
        image:=/front/camera/image_raw semantic:=/front/camera/semantic \\
        params_file:=/path/to/my_flow_node.yaml

Arguments: namespace (default ""), image and semantic (the input topics the node's
relative `image` / `semantic` names are remapped to), params_file (default: the
installed config/flow_node.yaml), log_level (default "info"), dds_profile (the Fast DDS
profile given to the node when FASTRTPS_DEFAULT_PROFILES_FILE is not set: default the
installed config/fastdds_large_images.xml; docs/node.md says why the camera driver and
every consumer need it too).
Outputs are published under the namespace: flow, flow_color, motion_boundary, occlusion.
"""

import os


def generate_launch_description():
    """The launch description `ros2 launch` calls (launch packages imported here)."""
    from ament_index_python.packages import get_package_share_directory
    from launch.actions import DeclareLaunchArgument, SetEnvironmentVariable
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node

    from launch import LaunchDescription

    share = get_package_share_directory("semarflow_ros")
    default_params = os.path.join(share, "config", "flow_node.yaml")
    default_profile = os.path.join(share, "config", "fastdds_large_images.xml")
    args = [
        DeclareLaunchArgument("namespace", default_value="", description="node namespace"),
        DeclareLaunchArgument("image", default_value="image",
                              description="camera topic (sensor_msgs/Image)"),
        DeclareLaunchArgument("semantic", default_value="semantic",
                              description="label map topic (sensor_msgs/Image mono8)"),
        DeclareLaunchArgument("params_file", default_value=default_params,
                              description="ROS 2 parameter file for flow_node"),
        DeclareLaunchArgument("log_level", default_value="info", description="ROS log level"),
        DeclareLaunchArgument("dds_profile", default_value=default_profile,
                              description="Fast DDS profile (when FASTRTPS_DEFAULT_PROFILES_FILE "
                                          "is unset)"),
    ]
    if "FASTRTPS_DEFAULT_PROFILES_FILE" not in os.environ:  # the user's choice wins
        args.append(SetEnvironmentVariable("FASTRTPS_DEFAULT_PROFILES_FILE",
                                           LaunchConfiguration("dds_profile")))
    node = Node(
        package="semarflow_ros",
        executable="flow_node",
        name="flow_node",
        namespace=LaunchConfiguration("namespace"),
        parameters=[LaunchConfiguration("params_file")],
        remappings=[("image", LaunchConfiguration("image")),
                    ("semantic", LaunchConfiguration("semantic"))],
        arguments=["--ros-args", "--log-level", LaunchConfiguration("log_level")],
        output="screen",
        emulate_tty=True,
    )
    return LaunchDescription([*args, node])
