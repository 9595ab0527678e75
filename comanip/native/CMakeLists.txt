# comanip's compiled per-period code, built by scikit-build-core (pyproject.toml) into comanip/_native.
cmake_minimum_required(VERSION 3.18)
project(comanip_native LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(Python 3.10 REQUIRED COMPONENTS Interpreter Development.Module)

# Pinocchio, Eigen and Boost come from PyPI wheels (libpinocchio, cmeel-eigen, cmeel-boost), each in a
# `cmeel.prefix` folder of some site-packages. pip can put them in two places: the environment comanip is
# installed into (the interpreter's own site-packages: `pin` brings libpinocchio and cmeel-boost, not Eigen)
# and pip's isolated build environment (the build requirements of pyproject.toml, on CMAKE_PREFIX_PATH under
# scikit-build-core). Each of the three is looked for in every candidate, separately:
#   - Pinocchio: the installation environment's first, since the module links the libpinocchio_default.so
#     that comanip will run with; another version elsewhere is reported and ignored;
#   - Eigen and Boost: the prefix that holds the chosen Pinocchio first, then the others.
# Nothing is cached (a kept build folder must not point into a build environment pip has deleted); a plain
# `cmake` run takes -DCOMANIP_CMEEL_PREFIXES="<site-packages>/cmeel.prefix;..." instead.
function(comanip_header_version out file regex)
  file(STRINGS "${file}" _line REGEX "${regex}" LIMIT_COUNT 1)
  string(REGEX REPLACE ".*${regex}.*" "\\1" _v "${_line}")
  set(${out} "${_v}" PARENT_SCOPE)
endfunction()

if(NOT COMANIP_CMEEL_PREFIXES)
  execute_process(
    COMMAND "${Python_EXECUTABLE}" -c
            "import sysconfig, sys; p = sysconfig.get_paths(); sys.stdout.write(p['purelib'] + ';' + p['platlib'])"
    OUTPUT_VARIABLE _site)
  foreach(_dir IN LISTS _site CMAKE_PREFIX_PATH)
    if(EXISTS "${_dir}/cmeel.prefix/include")
      get_filename_component(_p "${_dir}/cmeel.prefix" REALPATH)
      list(APPEND COMANIP_CMEEL_PREFIXES "${_p}")
    endif()
  endforeach()
  list(REMOVE_DUPLICATES COMANIP_CMEEL_PREFIXES)
endif()

set(_pin_prefix "")
foreach(_p IN LISTS COMANIP_CMEEL_PREFIXES)
  set(_h "${_p}/include/pinocchio/config.hpp")
  if(EXISTS "${_h}" AND EXISTS "${_p}/lib/libpinocchio_default.so")
    comanip_header_version(_v "${_h}" "#[ \t]*define PINOCCHIO_VERSION \"([0-9.]+)\"")
    if(NOT _pin_prefix)
      set(_pin_prefix "${_p}")
      set(_pin_version "${_v}")
    elseif(NOT _v STREQUAL _pin_version)
      message(WARNING "comanip: Pinocchio ${_v} in ${_p} is not used: building against "
                      "${_pin_version} in ${_pin_prefix}, the one comanip will run with")
    endif()
  endif()
endforeach()
if(NOT _pin_prefix)
  message(FATAL_ERROR
    "comanip: Pinocchio's headers and libpinocchio_default.so not found in any cmeel prefix "
    "(${COMANIP_CMEEL_PREFIXES}). Install the build requirements of pyproject.toml (libpinocchio, cmeel-eigen, "
    "cmeel-boost), or install without the compiled part: SKBUILD_WHEEL_CMAKE=false pip install .")
endif()

# the first prefix holding `header`, the chosen Pinocchio's first
function(comanip_find out header what)
  foreach(_p IN ITEMS "${_pin_prefix}" LISTS COMANIP_CMEEL_PREFIXES)
    foreach(_sub IN ITEMS include include/eigen3)
      if(EXISTS "${_p}/${_sub}/${header}")
        set(${out} "${_p}/${_sub}" PARENT_SCOPE)
        return()
      endif()
    endforeach()
  endforeach()
  message(FATAL_ERROR
    "comanip: ${what} headers (${header}) not found in any cmeel prefix (${COMANIP_CMEEL_PREFIXES}). Install the "
    "build requirements of pyproject.toml, or install without the compiled part: SKBUILD_WHEEL_CMAKE=false pip "
    "install .")
endfunction()
comanip_find(EIGEN3_INCLUDE_DIR Eigen/Core "Eigen")
comanip_find(BOOST_INCLUDE_DIR boost/version.hpp "Boost")
comanip_header_version(_eigen_world "${EIGEN3_INCLUDE_DIR}/Eigen/src/Core/util/Macros.h" "#define EIGEN_WORLD_VERSION ([0-9]+)")
comanip_header_version(_eigen_major "${EIGEN3_INCLUDE_DIR}/Eigen/src/Core/util/Macros.h" "#define EIGEN_MAJOR_VERSION ([0-9]+)")
comanip_header_version(_eigen_minor "${EIGEN3_INCLUDE_DIR}/Eigen/src/Core/util/Macros.h" "#define EIGEN_MINOR_VERSION ([0-9]+)")
comanip_header_version(_boost_version "${BOOST_INCLUDE_DIR}/boost/version.hpp" "#define BOOST_LIB_VERSION \"([0-9_]+)\"")
message(STATUS "comanip: Pinocchio ${_pin_version} from ${_pin_prefix}")
message(STATUS "comanip: Eigen ${_eigen_world}.${_eigen_major}.${_eigen_minor} from ${EIGEN3_INCLUDE_DIR}")
message(STATUS "comanip: Boost ${_boost_version} from ${BOOST_INCLUDE_DIR}")

# nanobind's CMake package: on CMAKE_PREFIX_PATH under scikit-build-core, else from the interpreter
find_package(nanobind CONFIG QUIET)
if(NOT nanobind_FOUND)
  execute_process(
    COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
    OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE nanobind_ROOT)
  find_package(nanobind CONFIG REQUIRED)
endif()

nanobind_add_module(_native NB_STATIC plant.cpp otg.cpp otg2d.cpp controller.cpp ik.cpp schedule.cpp
                    otg_bindings.cpp controller_bindings.cpp simulate.cpp
                    realtime.cpp realtime_bindings.cpp udp.cpp udp_bindings.cpp)
# the trajectory generator and the simulator's operator and sensor repeat the Python's arithmetic exactly: no
# fused multiply-add
set_source_files_properties(otg.cpp otg2d.cpp simulate.cpp PROPERTIES COMPILE_OPTIONS -ffp-contract=off)
target_include_directories(_native SYSTEM PRIVATE "${_pin_prefix}/include" "${EIGEN3_INCLUDE_DIR}" "${BOOST_INCLUDE_DIR}")
# Pinocchio's compile definitions (its CMake package's), and its algorithms taken from libpinocchio_default.so
# (PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION declares them extern): plant.cpp instantiates none of them, which
# is most of the compile's time and memory. The library is found at run time next to the Pinocchio that
# `import pinocchio` loads (site-packages/cmeel.prefix/lib, beside site-packages/comanip).
target_compile_definitions(_native PRIVATE
  PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION
  BOOST_MPL_CFG_NO_PREPROCESSED_HEADERS BOOST_MPL_LIMIT_LIST_SIZE=30 BOOST_MPL_LIMIT_VECTOR_SIZE=30
  BOOST_FUSION_INVOKE_MAX_ARITY=12)
target_link_libraries(_native PRIVATE "${_pin_prefix}/lib/libpinocchio_default.so")
set_target_properties(_native PROPERTIES INSTALL_RPATH "$ORIGIN/../cmeel.prefix/lib" BUILD_WITH_INSTALL_RPATH ON)
target_compile_options(_native PRIVATE -O3)
install(TARGETS _native LIBRARY DESTINATION comanip)
