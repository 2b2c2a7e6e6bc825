find_package(Catch2 2 REQUIRED)
include(CTest)
include(Catch)

# One binary, several translation units, listed slowest to compile first: make -j2 starts them
# in this order, and with the two longest (slsqp_projection, manifold) started last the two
# cores sat half idle at the end (`time cmake --build <dir> -j2` of the sanitizer build of
# .ci/run: 497 s that way, 429 s this way).
set(cmc_test_sources "")
# The convergence suites over random points and problems: the SLSQP policy's invariants and
# its agreement with the Newton policy, and the dense drivers. The sanitizer build of CI leaves
# them out: they run the kernels that the other translation units test with every bad input,
# and they are a third of that build's compile time.
option(CMC_TEST_CONVERGENCE_SUITES "Build the random-point SLSQP and dense-driver suites" ON)
if(NLopt_FOUND AND CMC_TEST_CONVERGENCE_SUITES)
  list(APPEND cmc_test_sources slsqp_invariants_test.cpp)
endif()
# The NLopt SLSQP retraction policy, when NLopt is installed.
if(NLopt_FOUND)
  list(APPEND cmc_test_sources slsqp_projection_test.cpp)
endif()
list(APPEND cmc_test_sources
  manifold_test.cpp
  hard_input_test.cpp
  sparse_component_test.cpp
  sparse_lm_test.cpp
  sparse_step_qp_test.cpp
  problem_test.cpp
  bounds_test.cpp
  baselines_test.cpp)
if(CMC_TEST_CONVERGENCE_SUITES)
  list(APPEND cmc_test_sources drivers_test.cpp gradient_descent_test.cpp)
endif()
list(APPEND cmc_test_sources
  main.cpp
  functor_test.cpp
  derivative_check_test.cpp
  qp_test.cpp)
# The benchmarks' own problem code (bench/chain, bench/hs) is tested here too. The sanitizer
# build of CI turns it off: it is not library code, and it is the slowest to compile there.
option(CMC_TEST_BENCH_CODE "Test the benchmarks' problem code (bench/chain, bench/hs)" ON)
if(CMC_TEST_BENCH_CODE)
  list(APPEND cmc_test_sources chain_problem_test.cpp)
endif()
# The quadruped's robot model (bench/quadruped) reads its URDF with liburdfdom.
find_package(PkgConfig QUIET)
if(PkgConfig_FOUND AND CMC_TEST_BENCH_CODE)
  pkg_check_modules(URDFDOM QUIET IMPORTED_TARGET urdfdom)
endif()
if(URDFDOM_FOUND)
  list(APPEND cmc_test_sources quadruped_robot_test.cpp quadruped_factors_test.cpp)
endif()
find_package(nlohmann_json 3 QUIET)
if(nlohmann_json_FOUND AND CMC_TEST_BENCH_CODE)
  list(APPEND cmc_test_sources hs_problem_test.cpp)
endif()
add_executable(cmc_tests ${cmc_test_sources})
target_link_libraries(cmc_tests PRIVATE cmc::cmc Catch2::Catch2)
cmc_warnings(cmc_tests)
# The test binaries are compiled at -O1 in Release (it comes after CMake's -O3, so it wins):
# about 30% less compile time (tests/drivers_test.cpp: 116 s against 164 s at -O3, one core),
# and the suite runs in well under a minute either way. Benchmarks and examples keep -O3.
set(cmc_test_optimization $<$<CONFIG:Release>:-O1>)
target_compile_options(cmc_tests PRIVATE ${cmc_test_optimization})
if(NLopt_FOUND)
  target_link_libraries(cmc_tests PRIVATE cmc::nlopt)
endif()
if(nlohmann_json_FOUND AND CMC_TEST_BENCH_CODE)
  target_link_libraries(cmc_tests PRIVATE nlohmann_json::nlohmann_json)
  target_compile_definitions(cmc_tests PRIVATE
    CMC_HS_PROBLEMS_FILE="${PROJECT_SOURCE_DIR}/bench/hs/hs_problems.json")
endif()
if(URDFDOM_FOUND)
  target_link_libraries(cmc_tests PRIVATE PkgConfig::URDFDOM)
  target_compile_definitions(cmc_tests PRIVATE
    CMC_VISION60_URDF="${PROJECT_SOURCE_DIR}/bench/quadruped/vision60.urdf")
endif()
catch_discover_tests(cmc_tests)

# The fixed-size kernels make no heap allocation (a plain program: it replaces malloc). The
# sanitizer build of CI leaves it out (the sanitizers bring their own malloc, and the kernels it
# runs are run by the other tests there too).
option(CMC_TEST_NO_ALLOCATION "Build and run the no-allocation test" ON)
if(CMC_TEST_NO_ALLOCATION)
  add_executable(no_allocation_test no_allocation_test.cpp)
  target_link_libraries(no_allocation_test PRIVATE cmc::cmc)
  target_compile_options(no_allocation_test PRIVATE ${cmc_test_optimization})
  cmc_warnings(no_allocation_test)
  add_test(NAME no_allocation COMMAND no_allocation_test)
endif()

# Misuse must fail to compile with a message that starts with "cmc:". Each case is a target
# excluded from the default build; the test builds it and expects the message.
set(CMC_COMPILE_FAIL_CASES
  missing_sizes "cmc: a functor must declare"
  wrong_signature "cmc: the functor needs"
  not_a_template "cmc: the call operator must be a template"
  mismatched_inputs "cmc: every functor of one Cmc takes the whole point"
  wrong_cost_size "cmc: the cost's kInputSize must equal"
  zero_tangent "cmc: as many equality outputs as variables"
  problem_block_size "cmc: a variable's size differs from the size the factor's Blocks declare"
  problem_handle_count "cmc: pass one variable handle per entry of the factor's Blocks"
  problem_not_a_handle "cmc: after the factor"
  problem_missing_blocks "cmc: a factor must declare"
  problem_wrong_signature "cmc: the factor needs"
  problem_not_template "cmc: the factor's call operator must be a template"
  problem_dynamic_block "cmc: a factor with a cmc::Dynamic block must declare"
  problem_empty_blocks "cmc: a factor must read at least one variable"
  problem_cost_sigma "the second argument is sigma"
  problem_initial_size "the initial value's compile-time size differs from N")
list(LENGTH CMC_COMPILE_FAIL_CASES n)
math(EXPR last "${n} - 1")
foreach(i RANGE 0 ${last} 2)
  math(EXPR j "${i} + 1")
  list(GET CMC_COMPILE_FAIL_CASES ${i} name)
  list(GET CMC_COMPILE_FAIL_CASES ${j} message)
  add_executable(compile_fail_${name} EXCLUDE_FROM_ALL compile_fail/${name}.cpp)
  target_link_libraries(compile_fail_${name} PRIVATE cmc::cmc)
  add_test(NAME compile_fail.${name}
    COMMAND ${CMAKE_COMMAND} --build ${CMAKE_BINARY_DIR} --target compile_fail_${name})
  set_tests_properties(compile_fail.${name} PROPERTIES
    PASS_REGULAR_EXPRESSION "${message}" LABELS compile_fail)
endforeach()

# Every public header compiles on its own.
if(CMC_HEADER_CHECK)
  file(GLOB cmc_public_headers RELATIVE ${PROJECT_SOURCE_DIR}/include
       ${PROJECT_SOURCE_DIR}/include/cmc/*.hpp ${PROJECT_SOURCE_DIR}/include/cmc/sparse/*.hpp)
  set(header_sources "")
  foreach(h ${cmc_public_headers})
    if(h STREQUAL "cmc/slsqp_projection.hpp" AND NOT NLopt_FOUND)
      continue()
    endif()
    string(MAKE_C_IDENTIFIER ${h} id)
    set(src ${CMAKE_CURRENT_BINARY_DIR}/header_check/${id}.cpp)
    file(WRITE ${src}.in "#include <${h}>\n#include <${h}>  // include guard works\n")
    configure_file(${src}.in ${src} COPYONLY)
    list(APPEND header_sources ${src})
  endforeach()
  add_library(cmc_header_check OBJECT ${header_sources})
  target_link_libraries(cmc_header_check PRIVATE cmc::cmc)
  if(NLopt_FOUND)
    target_link_libraries(cmc_header_check PRIVATE NLopt::nlopt)
  endif()
  cmc_warnings(cmc_header_check)
endif()
