<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>semarflow_ros</name>
  <version>0.1.0</version>
  <description>
    Dense optical flow for driving cameras with SemARFlow (ICCV 2023): a ROS 2 node that
    takes a camera stream and its semantic segmentation and publishes flow, flow colour,
    semantics-gated motion boundaries and occlusion; plus bag, training and evaluation tools.
  </description>
  <maintainer email="maintainers@semarflow-ros.invalid">SemARFlow ROS maintainers</maintainer>
  <license>MIT</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
