# The examples: the paper's Fig. 4 half-sphere solve and the Fig. 3 tangent cones and
# retractions. Their tests run the programs and check what they print.

add_executable(half_sphere half_sphere.cpp)
target_link_libraries(half_sphere PRIVATE cmc::cmc)
if(NLopt_FOUND)  # --retraction slsqp
  target_link_libraries(half_sphere PRIVATE cmc::nlopt)
  target_compile_definitions(half_sphere PRIVATE CMC_HAVE_NLOPT)
endif()
cmc_warnings(half_sphere)

add_executable(fig3_corners fig3_corners.cpp)
target_link_libraries(fig3_corners PRIVATE cmc::cmc)
cmc_warnings(fig3_corners)

# fig3_corners exits non-zero when a retraction fails or lands off the set.
add_test(NAME example.fig3_corners COMMAND fig3_corners)

# Bad flags must print usage and exit 2 (not crash, not run).
add_test(NAME example.half_sphere_bad_flag
  COMMAND sh -c "\"$0\" --gravity heavy 2>&1; test $? -eq 2" $<TARGET_FILE:half_sphere>)
set_tests_properties(example.half_sphere_bad_flag PROPERTIES PASS_REGULAR_EXPRESSION "usage:")

find_package(Python3 COMPONENTS Interpreter)
if(Python3_Interpreter_FOUND)
  # example.<name>: runs `half_sphere --json <flags>` into <name>.json (kept for plotting and
  # debugging), then checks it. A file rather than a pipe: sh has no pipefail, and a run that
  # exits non-zero must fail the test even if its JSON passes; the checker still runs first so
  # that the log says why.
  function(add_half_sphere_test name expect)
    set(out ${CMAKE_CURRENT_BINARY_DIR}/${name}.json)
    string(CONCAT script
      "\"$0\" --json \"$@\" > \"${out}\"; code=$?; "
      "\"${Python3_EXECUTABLE}\" \"${CMAKE_CURRENT_SOURCE_DIR}/check_half_sphere.py\" "
      "--expect ${expect} \"${out}\" || exit 1; exit $code")
    add_test(NAME example.${name} COMMAND sh -c "${script}" $<TARGET_FILE:half_sphere> ${ARGN})
  endfunction()
  add_half_sphere_test(half_sphere_json equator)  # the defaults: gravity wins, equator
  add_half_sphere_test(half_sphere_interior interior --target 1,1,2 --gravity 1)
  add_half_sphere_test(half_sphere_projected_start equator
    --start 3,4,-1 --target 0,-2,-1 --gravity 0)
  add_half_sphere_test(half_sphere_stiff_interior interior
    --start -1,0,0 --target -0.5,0.3,3 --gravity 2 --stiffness 5)
  # The SLSQP retraction policy must reach the same (closed-form) minimizers.
  if(NLopt_FOUND)
    add_half_sphere_test(half_sphere_slsqp_equator equator --retraction slsqp)
    add_half_sphere_test(half_sphere_slsqp_interior interior
      --target 1,1,2 --gravity 1 --retraction slsqp)
  endif()
endif()

# The paper's estimation scenario: exits non-zero unless both drivers converge and LM needs
# fewer iterations than gradient descent.
add_executable(half_sphere_estimation half_sphere_estimation.cpp)
target_link_libraries(half_sphere_estimation PRIVATE cmc::cmc)
cmc_warnings(half_sphere_estimation)
add_test(NAME example.half_sphere_estimation COMMAND half_sphere_estimation)
