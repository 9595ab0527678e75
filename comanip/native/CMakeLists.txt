# comanip's compiled per-period code, built by scikit-build-core (pyproject.toml) into comanip/_native.
cmake_minimum_required(VERSION 3.18)
project(comanip_native LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(Python 3.10 REQUIRED COMPONENTS Interpreter Development.Module)

# Pinocchio, Eigen and Boost's headers come from the PyPI wheels the build installs (their cmeel prefix,
# site-packages/cmeel.prefix): the same Pinocchio the Python package runs on. Only headers are used (the
# algorithms are templates). scikit-build-core puts the build environment's site-packages on
# CMAKE_PREFIX_PATH; a plain `cmake` run finds the interpreter's own, or takes -DCMEEL_PREFIX=...
if(NOT CMEEL_PREFIX)
  execute_process(
    COMMAND "${Python_EXECUTABLE}" -c "import sysconfig, sys; sys.stdout.write(sysconfig.get_paths()['purelib'])"
    OUTPUT_VARIABLE _purelib)
  foreach(_dir IN LISTS CMAKE_PREFIX_PATH _purelib)
    if(EXISTS "${_dir}/cmeel.prefix/include/pinocchio/multibody.hpp")
      set(CMEEL_PREFIX "${_dir}/cmeel.prefix")
      break()
    endif()
  endforeach()
endif()
find_path(PINOCCHIO_INCLUDE_DIR pinocchio/multibody.hpp HINTS "${CMEEL_PREFIX}/include" NO_DEFAULT_PATH)
find_path(EIGEN3_INCLUDE_DIR Eigen/Core HINTS "${CMEEL_PREFIX}/include/eigen3" NO_DEFAULT_PATH)
find_path(BOOST_INCLUDE_DIR boost/variant.hpp HINTS "${CMEEL_PREFIX}/include" NO_DEFAULT_PATH)
if(NOT PINOCCHIO_INCLUDE_DIR OR NOT EIGEN3_INCLUDE_DIR OR NOT BOOST_INCLUDE_DIR)
  message(FATAL_ERROR
    "comanip: Pinocchio, Eigen or Boost headers not found (looked for cmeel.prefix/include in "
    "${CMAKE_PREFIX_PATH} ${_purelib}). Install the build requirements of pyproject.toml "
    "(libpinocchio, cmeel-eigen), or pass -DCMEEL_PREFIX=<site-packages>/cmeel.prefix.")
endif()
message(STATUS "comanip: Pinocchio headers in ${PINOCCHIO_INCLUDE_DIR}, Eigen in ${EIGEN3_INCLUDE_DIR}")

# nanobind's CMake package: on CMAKE_PREFIX_PATH under scikit-build-core, else from the interpreter
find_package(nanobind CONFIG QUIET)
if(NOT nanobind_FOUND)
  execute_process(
    COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
    OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE nanobind_ROOT)
  find_package(nanobind CONFIG REQUIRED)
endif()

nanobind_add_module(_native NB_STATIC plant.cpp)
target_include_directories(_native SYSTEM PRIVATE ${PINOCCHIO_INCLUDE_DIR} ${EIGEN3_INCLUDE_DIR} ${BOOST_INCLUDE_DIR})
target_compile_definitions(_native PRIVATE BOOST_MPL_CFG_NO_PREPROCESSED_HEADERS BOOST_MPL_LIMIT_LIST_SIZE=30 BOOST_MPL_LIMIT_VECTOR_SIZE=30 BOOST_FUSION_INVOKE_MAX_ARITY=12)
target_compile_options(_native PRIVATE -O3)
install(TARGETS _native LIBRARY DESTINATION comanip)

