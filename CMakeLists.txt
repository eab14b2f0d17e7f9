# One build description for both front-ends: colcon (package.xml says ament_cmake) and pip
# (setup.py runs this CMake project into a staging prefix and ships the tree into the venv).
cmake_minimum_required(VERSION 3.20)
project(ctcr_planner)

# pip build outside a sourced ROS environment: the venv prefix is the ROS install prefix.
if(NOT DEFINED ENV{AMENT_PREFIX_PATH})
  find_package(Python3 REQUIRED COMPONENTS Interpreter)
  execute_process(
    COMMAND "${Python3_EXECUTABLE}" -c "import sys; print(sys.prefix)"
    OUTPUT_VARIABLE ros_prefix OUTPUT_STRIP_TRAILING_WHITESPACE COMMAND_ERROR_IS_FATAL ANY)
  set(ENV{AMENT_PREFIX_PATH} "${ros_prefix}")
  list(APPEND CMAKE_PREFIX_PATH "${ros_prefix}")
endif()

find_package(ament_cmake REQUIRED)
find_package(ament_cmake_python REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(nav_msgs REQUIRED)
find_package(shape_msgs REQUIRED)
include(cmake/drop_missing_include_dirs.cmake)

rosidl_generate_interfaces(${PROJECT_NAME}
  msg/ControlPoint.msg
  msg/ExecutionStatus.msg
  msg/ObstacleSet.msg
  msg/PlanProgress.msg
  msg/PlanRequest.msg
  msg/PlanResult.msg
  msg/RecordingStatus.msg
  srv/ComputePlan.srv
  action/Plan.action
  DEPENDENCIES builtin_interfaces std_msgs geometry_msgs nav_msgs shape_msgs)
ctcr_drop_source_prefixed_interface_dirs(${PROJECT_NAME}__rosidl_generator_py)

# The Python code goes into the package rosidl created (after it, so our __init__.py wins).
install(DIRECTORY ctcr_planner/
  DESTINATION "${PYTHON_INSTALL_DIR}/${PROJECT_NAME}"
  PATTERN "__pycache__" EXCLUDE
  PATTERN "*.pyc" EXCLUDE
  PATTERN ".*" EXCLUDE)

# ros2 run looks for executables in lib/<package>/. Each launcher puts its own prefix on
# AMENT_PREFIX_PATH when it is missing (started without a sourced environment).
# The list of executables is ctcr_planner/ros2_run.py's NODE_MODULES (setup.py derives the console
# scripts from it too).
find_package(Python3 REQUIRED COMPONENTS Interpreter)
set(ctcr_executables_source "${CMAKE_CURRENT_SOURCE_DIR}/ctcr_planner/ros2_run.py")
execute_process(
  COMMAND "${Python3_EXECUTABLE}" "${ctcr_executables_source}" --cmake-list
  OUTPUT_VARIABLE ctcr_executables OUTPUT_STRIP_TRAILING_WHITESPACE COMMAND_ERROR_IS_FATAL ANY)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS "${ctcr_executables_source}")
foreach(entry IN LISTS ctcr_executables)
  string(REPLACE "=" ";" parts "${entry}")
  list(GET parts 0 executable)
  list(GET parts 1 module)
  set(launcher "${CMAKE_CURRENT_BINARY_DIR}/launchers/${executable}")
  file(WRITE "${launcher}"
    "#!${Python3_EXECUTABLE}\n"
    "import sys\n"
    "from ctcr_planner.ros2_run import add_own_prefix\n"
    "add_own_prefix(__file__)  # before any ament index lookup\n"
    "from ${module} import main\n"
    "sys.exit(main())\n")
  # exec bit on the build-tree file: --symlink-install links to it.
  file(CHMOD "${launcher}" PERMISSIONS
    OWNER_READ OWNER_WRITE OWNER_EXECUTE GROUP_READ GROUP_EXECUTE WORLD_READ WORLD_EXECUTE)
  install(PROGRAMS "${launcher}" DESTINATION lib/${PROJECT_NAME})
endforeach()

install(DIRECTORY config DESTINATION share/${PROJECT_NAME})

if(BUILD_TESTING)
  find_package(ament_cmake_pytest REQUIRED)
  ament_add_pytest_test(pytest test TIMEOUT 600)
endif()

ament_package()
