cmake_minimum_required(VERSION 3.22)
project(flrs_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(std_msgs REQUIRED)

# Workaround for ROS 2 packages installed from Python wheels.
#
# The message packages published as Python wheels export imported targets
# (e.g. std_msgs::std_msgs__rosidl_generator_py) whose
# INTERFACE_INCLUDE_DIRECTORIES still name the include directory of the
# container they were built in (/opt/python/cp311-cp311/include/python3.11).
# CMake refuses to generate when an imported target names a directory that
# does not exist.  This function drops such entries -- absolute paths without
# generator expressions that are not on disk -- from every imported target of
# this directory.  Entries that exist are never touched, so on a normal ROS 2
# installation it changes nothing.  It runs deferred, at the end of this
# directory, so that it also sees the targets that rosidl_generate_interfaces()
# imports itself (e.g. service_msgs).
option(FLRS_STRIP_MISSING_IMPORTED_INCLUDE_DIRS
  "Remove non-existent include directories from imported targets" ON)

function(flrs_strip_missing_imported_include_dirs)
  get_directory_property(_targets IMPORTED_TARGETS)
  foreach(_target IN LISTS _targets)
    get_target_property(_dirs "${_target}" INTERFACE_INCLUDE_DIRECTORIES)
    if(NOT _dirs)
      continue()
    endif()
    set(_kept "")
    set(_changed FALSE)
    foreach(_dir IN LISTS _dirs)
      if(IS_ABSOLUTE "${_dir}" AND NOT _dir MATCHES "\\$<" AND NOT EXISTS "${_dir}")
        message(STATUS "${PROJECT_NAME}: dropping non-existent include dir "
          "'${_dir}' from imported target ${_target}")
        set(_changed TRUE)
      else()
        list(APPEND _kept "${_dir}")
      endif()
    endforeach()
    if(_changed)
      set_property(TARGET "${_target}" PROPERTY INTERFACE_INCLUDE_DIRECTORIES "${_kept}")
    endif()
  endforeach()
endfunction()

if(FLRS_STRIP_MISSING_IMPORTED_INCLUDE_DIRS)
  cmake_language(DEFER CALL flrs_strip_missing_imported_include_dirs)
endif()

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Contact.msg"
  "msg/ContactGeometry.msg"
  "msg/ContactForces.msg"
  "srv/SolveGrasp.srv"
  DEPENDENCIES builtin_interfaces geometry_msgs std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
