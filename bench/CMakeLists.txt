# Benchmarks of the cmc kernels (tangent space, cone projection, retraction, a whole solve),
# each in a fixed-size and a Dynamic-size variant. bench/fixed_vs_dynamic.py compares them.
find_package(benchmark REQUIRED)

add_executable(kernels_benchmark kernels_benchmark.cpp)
target_link_libraries(kernels_benchmark PRIVATE cmc::cmc benchmark::benchmark)
# Reuses the CMCs of the tests (tests/test_problems.hpp).
target_include_directories(kernels_benchmark PRIVATE ${PROJECT_SOURCE_DIR}/tests)
cmc_warnings(kernels_benchmark)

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
