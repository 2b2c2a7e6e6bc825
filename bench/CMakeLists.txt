# Benchmarks of the cmc kernels (tangent space, cone projection, retraction, a whole solve),
# each in a fixed-size and a Dynamic-size variant. bench/fixed_vs_dynamic.py compares them.
find_package(benchmark REQUIRED)

add_executable(kernels_benchmark kernels_benchmark.cpp)
target_link_libraries(kernels_benchmark PRIVATE cmc::cmc benchmark::benchmark)
# Reuses the CMCs of the tests (tests/test_problems.hpp).
target_include_directories(kernels_benchmark PRIVATE ${PROJECT_SOURCE_DIR}/tests)
cmc_warnings(kernels_benchmark)

# hs_suite: added by the lead
