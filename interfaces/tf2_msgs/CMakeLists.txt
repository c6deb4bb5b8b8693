# tf2_msgs/msg/TFMessage for a pip install (see scripts/build_tf2_msgs.sh): the same definition and package
# name as upstream, so its type hash matches every other ROS 2 Jazzy node.
cmake_minimum_required(VERSION 3.16)
project(tf2_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)

# The ROS wheels' exported Python-generator targets name the include directories of the machine that
# built the wheels (/opt/python/...); point them at this interpreter's and numpy's.
find_package(Python3 REQUIRED COMPONENTS Interpreter Development NumPy)
foreach(pkg geometry_msgs std_msgs builtin_interfaces)
  set(target ${pkg}::${pkg}__rosidl_generator_py)
  if(TARGET ${target})
    set_target_properties(${target} PROPERTIES
      INTERFACE_INCLUDE_DIRECTORIES "${Python3_INCLUDE_DIRS};${Python3_NumPy_INCLUDE_DIRS}")
  endif()
endforeach()

rosidl_generate_interfaces(${PROJECT_NAME} "msg/TFMessage.msg" DEPENDENCIES geometry_msgs)
ament_export_dependencies(rosidl_default_runtime)
ament_package()
