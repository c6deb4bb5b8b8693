<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>maskmvs_ros</name>
  <version>0.1.0</version>
  <description>Live multi-view metric depth from a posed camera stream with MaskMVS (Hou, Solin, Kannala, SCIA 2019).</description>
  <maintainer email="maintainers@maskmvs-ros.invalid">maskmvs_ros maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <!-- ROS packages -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- Python libraries with rosdep keys -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-pytorch-pip</exec_depend>
  <!-- No rosdep key: rosbags, apsw (rosbags' SQLite reader), mcap, safetensors and ray (maskmvs batch) are pip installs (README,
       "Install in a ROS workspace"), with the pins of requirements.txt:
       pip install rosbags==0.11.9 apsw==3.55.0.0 mcap==1.6.0 safetensors==0.8.0 ray==2.61.0 -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-psutil</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
