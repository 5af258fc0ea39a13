cmake_minimum_required(VERSION 3.16)
project(wave_stereo_ros C CXX)

find_package(ament_cmake REQUIRED)
find_package(ament_cmake_python REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

# Generates the Python module wave_stereo_ros.msg (plus C/C++ type support) and installs
# msg/*.msg and .idl under share/. It also installs the generated Python package, which has the
# same name as ours, through ament_python_install_package().
rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/StereoInferenceInfo.msg"
  DEPENDENCIES std_msgs
)

# scripts/setup.sh keeps its venv inside this source tree, so the numpy include folder that
# rosidl_generator_py adds as a PUBLIC include lies under the source directory, which CMake
# refuses in an installed export. That folder matters only while building the extension: keep it
# for the build and leave it out of the export. (Outside such a venv the loop changes nothing.)
set(_py_target ${PROJECT_NAME}__rosidl_generator_py)
get_target_property(_py_includes ${_py_target} INTERFACE_INCLUDE_DIRECTORIES)
set(_build_only_includes "")
foreach(_dir IN LISTS _py_includes)
  string(FIND "${_dir}/" "${CMAKE_SOURCE_DIR}/" _in_source)
  if(_in_source EQUAL 0)
    set(_dir "$<BUILD_INTERFACE:${_dir}>")
  endif()
  list(APPEND _build_only_includes "${_dir}")
endforeach()
set_target_properties(${_py_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_build_only_includes}")

# ament_python_install_package() may be called only once per package name and rosidl has used
# it, so our sources are merged into the same folder with install(DIRECTORY). Install rules run
# in the order they are declared: our __init__.py replaces the empty generated one.
install(DIRECTORY ${PROJECT_NAME}/
  DESTINATION ${PYTHON_INSTALL_DIR}/${PROJECT_NAME}
  PATTERN "__pycache__" EXCLUDE
  PATTERN "*.pyc" EXCLUDE
)

# One launcher per console script listed in setup.cfg, in lib/<package>/ where `ros2 run` looks.
# Reconfigure when setup.cfg changes, so a newly listed executable gets its launcher.
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS setup.cfg)
file(STRINGS setup.cfg _console_scripts
  REGEX "^[ \t]+[A-Za-z0-9_]+[ \t]*=[ \t]*[A-Za-z0-9_.]+:[A-Za-z0-9_]+[ \t]*$")
if(NOT _console_scripts)
  message(FATAL_ERROR "setup.cfg lists no console_scripts (name = module:function)")
endif()
foreach(_line IN LISTS _console_scripts)
  string(REGEX MATCH "([A-Za-z0-9_]+)[ \t]*=[ \t]*([A-Za-z0-9_.]+):([A-Za-z0-9_]+)" _ "${_line}")
  set(_name "${CMAKE_MATCH_1}")
  set(ENTRY_MODULE "${CMAKE_MATCH_2}")
  set(ENTRY_FUNCTION "${CMAKE_MATCH_3}")
  configure_file(scripts/launcher.py.in "${CMAKE_CURRENT_BINARY_DIR}/launchers/${_name}" @ONLY)
  install(PROGRAMS "${CMAKE_CURRENT_BINARY_DIR}/launchers/${_name}"
    DESTINATION lib/${PROJECT_NAME})
endforeach()

install(DIRECTORY config/ DESTINATION share/${PROJECT_NAME}/config FILES_MATCHING PATTERN "*.yaml"
  PATTERN "*.xml")
install(DIRECTORY launch/ DESTINATION share/${PROJECT_NAME}/launch FILES_MATCHING PATTERN "*.py")

if(BUILD_TESTING)
  # `colcon test` runs the pytest suite of test/ against the install (scripts/setup.sh builds with
  # BUILD_TESTING=OFF and runs the same suite through scripts/test.sh instead).
  find_package(ament_cmake_pytest REQUIRED)
  ament_add_pytest_test(pytest test TIMEOUT 3600 WORKING_DIRECTORY "${CMAKE_CURRENT_SOURCE_DIR}")
endif()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
