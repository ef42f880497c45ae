cmake_minimum_required(VERSION 3.16)
project(rz_msgs)

# A plain ROS 2 interface package: `colcon build --packages-select rz_msgs` on a ROS install.
# sim_bridge/setup_venv.sh also builds it with plain cmake from pip-installed ROS build tools
# (see ../../sim_bridge/setup_venv.sh).

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Observation.msg"
  "msg/Action.msg"
  "msg/StepFeedback.msg"
  "msg/PerturbationInfo.msg"
  "msg/SearchInfo.msg"
  "msg/AgentDiagnostics.msg"
  DEPENDENCIES builtin_interfaces std_msgs
)

# Workaround for ROS 2 installed from PyPI wheels (ros-*-msgs): their exported CMake targets
# `<pkg>__rosidl_generator_py` carry INTERFACE_INCLUDE_DIRECTORIES from the machine that built the
# wheels (e.g. /opt/python/...), and CMake stops at generation time with "includes non-existent
# path". Drop only the entries that do not exist on this machine; the Python/NumPy include
# directories are supplied by rosidl_generator_py's own find_package(Python3 ... NumPy).
# On a normal ROS install every path exists, so this loop changes nothing.
get_directory_property(_rz_imported_targets IMPORTED_TARGETS)
foreach(_rz_target IN LISTS _rz_imported_targets)
  if(NOT _rz_target MATCHES "__rosidl_generator_py$")
    continue()
  endif()
  get_target_property(_rz_dirs ${_rz_target} INTERFACE_INCLUDE_DIRECTORIES)
  if(NOT _rz_dirs)
    continue()
  endif()
  set(_rz_kept "")
  set(_rz_dropped "")
  foreach(_rz_dir IN LISTS _rz_dirs)
    # Generator expressions cannot be checked at configure time: keep them untouched.
    if(_rz_dir MATCHES "^\\$<" OR EXISTS "${_rz_dir}")
      list(APPEND _rz_kept "${_rz_dir}")
    else()
      list(APPEND _rz_dropped "${_rz_dir}")
    endif()
  endforeach()
  if(_rz_dropped)
    message(STATUS "rz_msgs: dropping non-existent include dirs of ${_rz_target}: ${_rz_dropped}")
    set_target_properties(${_rz_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_rz_kept}")
  endif()
endforeach()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
