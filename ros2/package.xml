<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pushsense-ros2</name>
  <version>0.1.0</version>
  <description>
    pushsense on ROS 2: how hard and which way a person pushes the robot, estimated from its
    drive currents, published as geometry_msgs/WrenchStamped; the compliance controller's
    commands as geometry_msgs/Twist; the estimator's health as diagnostic_msgs/DiagnosticArray.
    A pure-Rust node (ros2-client over RustDDS), built with colcon-ros-cargo.
  </description>
  <maintainer email="pushsense@example.invalid">pushsense developers</maintainer>
  <license>MIT OR Apache-2.0</license>

  <!-- Messages it speaks (no generated bindings: the Rust types mirror them, ros2/src/msgs.rs). -->
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <!-- The launch file. -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <export>
    <build_type>ament_cargo</build_type>
  </export>
</package>
