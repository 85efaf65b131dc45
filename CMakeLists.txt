cmake_minimum_required(VERSION 3.18)
project(endoarch LANGUAGES CXX)

# Physics core of endoarch. Units in the core: SI (m, kg, s, N, Pa, rad); see cpp/include/endoarch/rod.hpp.
option(ENDOARCH_BUILD_PYTHON "Build the pybind11 module endoarch._core" OFF)
option(ENDOARCH_BUILD_TESTS "Build the GoogleTest solver tests (run them with ctest)" OFF)
option(ENDOARCH_NATIVE "Optimise for this CPU (-march=native); off so wheels run on any x86-64" OFF)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

# ---- system libraries (Debian packages named in the errors) -------------------------------
find_package(Eigen3 3.3 CONFIG QUIET)
if(NOT Eigen3_FOUND)
  message(FATAL_ERROR "Eigen 3 not found: install the Debian package libeigen3-dev")
endif()
find_package(fcl CONFIG QUIET)
if(NOT fcl_FOUND)
  message(FATAL_ERROR "FCL not found: install the Debian package libfcl-dev")
endif()
# Debian's SuiteSparse 5 ships no CMake package for CHOLMOD: locate header and libraries directly.
find_path(CHOLMOD_INCLUDE_DIR cholmod.h PATH_SUFFIXES suitesparse)
find_library(CHOLMOD_LIBRARY cholmod)
find_library(SUITESPARSE_CONFIG_LIBRARY suitesparseconfig)
if(NOT CHOLMOD_INCLUDE_DIR OR NOT CHOLMOD_LIBRARY OR NOT SUITESPARSE_CONFIG_LIBRARY)
  message(FATAL_ERROR "CHOLMOD (SuiteSparse) not found: install the Debian package libsuitesparse-dev")
endif()

# ---- the core library: one source per topic ----------------------------------------------
file(GLOB ENDOARCH_CORE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cpp/src/*.cpp)
add_library(endoarch_core STATIC ${ENDOARCH_CORE_SOURCES})
target_include_directories(endoarch_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/cpp/include)
target_include_directories(endoarch_core SYSTEM PUBLIC ${CHOLMOD_INCLUDE_DIR})
target_link_libraries(endoarch_core PUBLIC Eigen3::Eigen fcl ${CHOLMOD_LIBRARY} ${SUITESPARSE_CONFIG_LIBRARY})
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  # no contraction into FMA (which -march flags or the AVX-512 kernels would allow): the SIMD and
  # scalar kernels then round alike, bit for bit, on every machine
  target_compile_options(endoarch_core PRIVATE -Wall -Wextra -Wno-unused-parameter -ffp-contract=off)
  if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
    # the SIMD kernels pass lane vectors only between always-inlined functions: no ABI is crossed
    target_compile_options(endoarch_core PRIVATE -Wno-psabi)
  endif()
  if(ENDOARCH_NATIVE)
    target_compile_options(endoarch_core PUBLIC -march=native)
  endif()
  # the lumen field's square roots vectorise only without errno (its arguments are sums of squares)
  set_source_files_properties(${CMAKE_CURRENT_SOURCE_DIR}/cpp/src/lumen_field.cpp PROPERTIES COMPILE_OPTIONS -fno-math-errno)
endif()

# ---- Python module ------------------------------------------------------------------------
if(ENDOARCH_BUILD_PYTHON)
  find_package(Python 3.10 COMPONENTS Interpreter Development.Module REQUIRED)
  find_package(pybind11 CONFIG REQUIRED)
  file(GLOB ENDOARCH_BINDING_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bindings/*.cpp)
  pybind11_add_module(_core ${ENDOARCH_BINDING_SOURCES})
  target_link_libraries(_core PRIVATE endoarch_core)
  install(TARGETS _core DESTINATION endoarch)
endif()

# ---- C++ tests: one GoogleTest executable per tests/cpp/test_<topic>.cpp --------------------
if(ENDOARCH_BUILD_TESTS)
  find_package(GTest QUIET)
  if(NOT GTest_FOUND)
    message(FATAL_ERROR "GoogleTest not found: install the Debian package libgtest-dev")
  endif()
  enable_testing()
  include(GoogleTest)
  file(GLOB ENDOARCH_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tests/cpp/test_*.cpp)
  foreach(src ${ENDOARCH_TEST_SOURCES})
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} ${src})
    target_link_libraries(${name} PRIVATE endoarch_core GTest::gtest GTest::gtest_main)
    gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60)
  endforeach()
  # the SIMD kernels' other builds, which an AVX-512 machine would otherwise skip: AVX and the
  # x86-64 baseline (SSE2)
  foreach(isa AVX512 AVX)
    add_test(NAME SimdKernels.WithoutIsa${isa} COMMAND test_element --gtest_filter=Element.Batch*)
    set_tests_properties(SimdKernels.WithoutIsa${isa} PROPERTIES ENVIRONMENT ENDOARCH_NO_${isa}=1)
  endforeach()
  # the distance field's candidate bounds without AVX (its SSE loop): exact nodes all the same
  add_test(NAME SimdKernels.VesselSdfWithoutIsaAVX COMMAND test_vessel --gtest_filter=VesselSdf.*)
  set_tests_properties(SimdKernels.VesselSdfWithoutIsaAVX PROPERTIES ENVIRONMENT ENDOARCH_NO_AVX=1)
endif()
