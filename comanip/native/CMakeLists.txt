# comanip's compiled per-period code, built by scikit-build-core (pyproject.toml) into comanip/_native.
cmake_minimum_required(VERSION 3.18)
project(comanip_native LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(Python 3.10 REQUIRED COMPONENTS Interpreter Development.Module)

# Pinocchio, Eigen and Boost's headers come from the PyPI wheels the build installs (pin's cmeel prefix):
# the same Pinocchio the Python package runs on. Only headers are used (the algorithms are templates).
execute_process(
  COMMAND "${Python_EXECUTABLE}" -c "import cmeel, sys; sys.stdout.write(cmeel.cmeel_prefix if hasattr(cmeel, 'cmeel_prefix') else '')"
  OUTPUT_VARIABLE CMEEL_PREFIX)
if(NOT CMEEL_PREFIX)
  execute_process(
    COMMAND "${Python_EXECUTABLE}" -c "import sysconfig, os, sys; sys.stdout.write(os.path.join(sysconfig.get_paths()['purelib'], 'cmeel.prefix'))"
    OUTPUT_VARIABLE CMEEL_PREFIX)
endif()
find_path(PINOCCHIO_INCLUDE_DIR pinocchio/multibody.hpp HINTS "${CMEEL_PREFIX}/include" REQUIRED)
find_path(EIGEN3_INCLUDE_DIR Eigen/Core HINTS "${CMEEL_PREFIX}/include/eigen3" PATH_SUFFIXES eigen3 REQUIRED)
find_path(BOOST_INCLUDE_DIR boost/variant.hpp HINTS "${CMEEL_PREFIX}/include" REQUIRED)
message(STATUS "comanip: Pinocchio headers in ${PINOCCHIO_INCLUDE_DIR}, Eigen in ${EIGEN3_INCLUDE_DIR}")

execute_process(
  COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
  OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE nanobind_ROOT)
find_package(nanobind CONFIG REQUIRED)

nanobind_add_module(_native NB_STATIC plant.cpp)
target_include_directories(_native SYSTEM PRIVATE ${PINOCCHIO_INCLUDE_DIR} ${EIGEN3_INCLUDE_DIR} ${BOOST_INCLUDE_DIR})
target_compile_definitions(_native PRIVATE BOOST_MPL_CFG_NO_PREPROCESSED_HEADERS BOOST_MPL_LIMIT_LIST_SIZE=30 BOOST_MPL_LIMIT_VECTOR_SIZE=30 BOOST_FUSION_INVOKE_MAX_ARITY=12)
target_compile_options(_native PRIVATE -O3)
install(TARGETS _native LIBRARY DESTINATION comanip)

