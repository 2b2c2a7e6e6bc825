# Benchmarks of the cmc kernels (tangent space, cone projection, retraction, a whole solve),
# each in a fixed-size and a Dynamic-size variant. bench/fixed_vs_dynamic.py compares them.
# The timing binaries (Google Benchmark) are built unless CMC_BUILD_TIMING_BENCHMARKS is off.
if(CMC_BUILD_TIMING_BENCHMARKS)
  find_package(benchmark REQUIRED)

  add_executable(kernels_benchmark kernels_benchmark.cpp)
  target_link_libraries(kernels_benchmark PRIVATE cmc::cmc benchmark::benchmark)
  # Reuses the CMCs of the tests (tests/test_problems.hpp).
  target_include_directories(kernels_benchmark PRIVATE ${PROJECT_SOURCE_DIR}/tests)
  cmc_warnings(kernels_benchmark)

  # Newton projection against the SLSQP policy on the same retractions.
  add_executable(retraction_policies_benchmark retraction_policies_benchmark.cpp)
  target_link_libraries(retraction_policies_benchmark PRIVATE cmc::nlopt benchmark::benchmark)
  target_include_directories(retraction_policies_benchmark PRIVATE ${PROJECT_SOURCE_DIR}/tests)
  cmc_warnings(retraction_policies_benchmark)

  # Cost of one LM iteration as the product grows (10, 100, 1000 half-sphere points).
  add_executable(lm_scaling_benchmark lm_scaling_benchmark.cpp)
  target_link_libraries(lm_scaling_benchmark PRIVATE cmc::cmc benchmark::benchmark)
  target_include_directories(lm_scaling_benchmark PRIVATE ${PROJECT_SOURCE_DIR}/tests)
  cmc_warnings(lm_scaling_benchmark)

  # One ParallelFor call on the thread pool against threads started per call.
  add_executable(parallel_benchmark parallel_benchmark.cpp)
  target_link_libraries(parallel_benchmark PRIVATE cmc::cmc benchmark::benchmark)
  cmc_warnings(parallel_benchmark)
endif()

# hs_suite: added by the lead
# The Hock-Schittkowski suite beside NLopt SLSQP and (when installed) IPOPT.
find_package(nlohmann_json 3 REQUIRED)
if(NOT NLopt_FOUND)
  message(FATAL_ERROR "hs_suite needs NLopt (libnlopt-cxx-dev)")
endif()
add_executable(hs_suite hs/hs_suite.cpp hs/hs_peers.cpp)
target_link_libraries(hs_suite PRIVATE cmc::nlopt nlohmann_json::nlohmann_json)
find_package(PkgConfig QUIET)
if(PkgConfig_FOUND)
  pkg_check_modules(IPOPT QUIET IMPORTED_TARGET ipopt)
endif()
if(IPOPT_FOUND)
  target_link_libraries(hs_suite PRIVATE PkgConfig::IPOPT)
  target_compile_definitions(hs_suite PRIVATE CMC_HAVE_IPOPT)
  message(STATUS "hs_suite: IPOPT peer enabled")
else()
  message(STATUS "hs_suite: IPOPT not found (coinor-libipopt-dev); the ipopt rows are skipped")
endif()
cmc_warnings(hs_suite)
if(CMC_BUILD_TESTS)
  add_test(NAME hs_suite
    COMMAND hs_suite --problems ${CMAKE_CURRENT_SOURCE_DIR}/hs/hs_problems.json
            --require-solved 31 --require-iterate-violation 1e-9)
endif()

# cmc_fuzz: random problems from several families, every driver with every retraction policy,
# each solve checked by the harness's own evaluation of the constraints (docs/fuzz.md).
# One Dynamic functor type keeps the cmc instantiations few (9 with the Newton policy, 3 with
# SLSQP), one source file per policy.
set(cmc_fuzz_sources fuzz/cmc_fuzz.cpp fuzz/families.cpp fuzz/problem.cpp fuzz/runner.cpp
  fuzz/solve_newton.cpp)
if(NLopt_FOUND)
  list(APPEND cmc_fuzz_sources fuzz/solve_slsqp.cpp)
endif()
add_executable(cmc_fuzz ${cmc_fuzz_sources})
target_link_libraries(cmc_fuzz PRIVATE cmc::cmc)
if(NLopt_FOUND)
  target_link_libraries(cmc_fuzz PRIVATE cmc::nlopt)
  target_compile_definitions(cmc_fuzz PRIVATE CMC_FUZZ_HAVE_NLOPT)
endif()
# Eigen's assertions stay on even in Release (-UNDEBUG comes after -DNDEBUG on the command
# line): an assertion is one of the failures the harness counts. -O2 rather than Release's -O3:
# about 15% less compile time (65 s against 76 s of CPU, GCC 12); the problems are tiny.
target_compile_options(cmc_fuzz PRIVATE -UNDEBUG -O2)
cmc_warnings(cmc_fuzz)
if(CMC_BUILD_TESTS)
  add_test(NAME fuzz_short COMMAND cmc_fuzz --solves 300 --seed 1)
endif()

# The planar-chain trajectory benchmark beside IPOPT (docs/chain.md).
add_subdirectory(chain)
add_subdirectory(quadruped)
