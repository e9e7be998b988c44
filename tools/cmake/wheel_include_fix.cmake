# Passed to every CMake package of ros_ws as -DCMAKE_PROJECT_INCLUDE=<this file> by
# tools/build_ws.sh; the packages themselves stay plain ament_cmake, correct on a real
# ROS 2 install.
#
# Why: the exported CMake targets of the ROS 2 message wheels from PyPI (e.g.
# std_msgs::std_msgs__rosidl_generator_py) carry the include directories of the machine
# the wheels were built on (/opt/python/cp311-cp311/include/python3.11 and
# .../site-packages/numpy/_core/include). Those do not exist here, and CMake's generate
# step fails on a missing INTERFACE_INCLUDE_DIRECTORIES entry of an imported target.
#
# The imported targets only exist after the package's find_package() calls, so the fix
# is deferred to the end of the top-level CMakeLists.txt. It only rewrites entries that
# do not exist and match those two patterns, so on a real install it does nothing.
cmake_minimum_required(VERSION 3.21)  # IMPORTED_TARGETS directory property

function(_ntv_collect_imported_targets dir out_var)
  get_property(_targets DIRECTORY "${dir}" PROPERTY IMPORTED_TARGETS)
  get_property(_subdirs DIRECTORY "${dir}" PROPERTY SUBDIRECTORIES)
  foreach(_sub IN LISTS _subdirs)
    _ntv_collect_imported_targets("${_sub}" _sub_targets)
    list(APPEND _targets ${_sub_targets})
  endforeach()
  set(${out_var} "${_targets}" PARENT_SCOPE)
endfunction()

function(_ntv_fix_wheel_include_paths)
  if(NOT Python3_EXECUTABLE)
    find_package(Python3 REQUIRED COMPONENTS Interpreter)
  endif()
  execute_process(
    COMMAND "${Python3_EXECUTABLE}" -c
      "import sysconfig, numpy; print(sysconfig.get_paths()['include'] + ';' + numpy.get_include())"
    OUTPUT_VARIABLE _paths OUTPUT_STRIP_TRAILING_WHITESPACE
    RESULT_VARIABLE _rc)
  if(NOT _rc EQUAL 0)
    message(WARNING "wheel_include_fix: cannot ask ${Python3_EXECUTABLE} for its include paths; leaving imported targets as they are")
    return()
  endif()
  list(GET _paths 0 _py_include)
  list(GET _paths 1 _np_include)

  _ntv_collect_imported_targets("${CMAKE_SOURCE_DIR}" _targets)
  set(_fixed 0)
  foreach(_t IN LISTS _targets)
    get_target_property(_dirs ${_t} INTERFACE_INCLUDE_DIRECTORIES)
    if(NOT _dirs)
      continue()
    endif()
    set(_new "")
    set(_changed FALSE)
    foreach(_d IN LISTS _dirs)
      if(NOT EXISTS "${_d}" AND _d MATCHES "/numpy/(_core|core)/include$")
        set(_d "${_np_include}")
        set(_changed TRUE)
      elseif(NOT EXISTS "${_d}" AND _d MATCHES "^/opt/python/[^/]+/include/python3")
        set(_d "${_py_include}")
        set(_changed TRUE)
      endif()
      list(APPEND _new "${_d}")
    endforeach()
    if(_changed)
      set_target_properties(${_t} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_new}")
      math(EXPR _fixed "${_fixed} + 1")
    endif()
  endforeach()
  message(STATUS "wheel_include_fix: rewrote build-machine include paths on ${_fixed} imported target(s)")
endfunction()

cmake_language(DEFER DIRECTORY "${CMAKE_SOURCE_DIR}" CALL _ntv_fix_wheel_include_paths)
