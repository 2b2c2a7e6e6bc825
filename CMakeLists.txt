cmake_minimum_required(VERSION 3.16)
project(cmc VERSION 0.2.0 DESCRIPTION "Optimization on constraint manifolds with corners"
        LANGUAGES CXX)

# Tests, examples and benchmarks are on when cmc is the top-level project.
if(CMAKE_SOURCE_DIR STREQUAL PROJECT_SOURCE_DIR)
  set(CMC_TOP_LEVEL ON)
else()
  set(CMC_TOP_LEVEL OFF)
endif()
option(CMC_BUILD_TESTS "Build the cmc tests" ${CMC_TOP_LEVEL})
option(CMC_BUILD_EXAMPLES "Build the cmc examples" ${CMC_TOP_LEVEL})
option(CMC_BUILD_BENCHMARKS "Build the cmc benchmarks" ${CMC_TOP_LEVEL})
# The Google Benchmark binaries (timings only, no test runs them); scripts/test.sh turns them off.
option(CMC_BUILD_TIMING_BENCHMARKS "Build the Google Benchmark timing binaries" ON)
option(CMC_HEADER_CHECK "Compile every public header on its own" ${CMC_TOP_LEVEL})

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

include(GNUInstallDirs)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)

add_library(cmc INTERFACE)
add_library(cmc::cmc ALIAS cmc)
target_include_directories(cmc INTERFACE
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(cmc INTERFACE Eigen3::Eigen)
target_compile_features(cmc INTERFACE cxx_std_17)

# The NLopt SLSQP retraction policy (cmc/slsqp_projection.hpp) is optional.
find_package(NLopt CONFIG QUIET)
if(NLopt_FOUND)
  add_library(cmc_nlopt INTERFACE)
  add_library(cmc::nlopt ALIAS cmc_nlopt)
  target_link_libraries(cmc_nlopt INTERFACE cmc NLopt::nlopt)
endif()

# ---- install / export: find_package(cmc CONFIG) brings Eigen along ----
include(CMakePackageConfigHelpers)
install(DIRECTORY include/cmc DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(TARGETS cmc EXPORT cmcTargets)
install(EXPORT cmcTargets NAMESPACE cmc:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/cmc)
configure_package_config_file(cmake/cmcConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/cmcConfig.cmake
  INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/cmc)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/cmcConfigVersion.cmake
  COMPATIBILITY SameMinorVersion ARCH_INDEPENDENT)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/cmcConfig.cmake
              ${CMAKE_CURRENT_BINARY_DIR}/cmcConfigVersion.cmake
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/cmc)

# Warnings for our own targets only (never forced on consumers).
# GCC 12 reports false positives inside Eigen's vectorized fixed-size kernels
# (-Wmaybe-uninitialized, -Wstringop-overread on 3-vectors); those two are off, the rest on.
function(cmc_warnings target)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic
    $<$<CXX_COMPILER_ID:GNU>:-Wno-maybe-uninitialized -Wno-stringop-overread>)
endfunction()

if(CMC_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
include(cmake/DocSnippets.cmake)  # the docs' C++ blocks, compiled and run as a test
if(CMC_BUILD_EXAMPLES)
  add_subdirectory(examples)
endif()
if(CMC_BUILD_BENCHMARKS)
  add_subdirectory(bench)
endif()
