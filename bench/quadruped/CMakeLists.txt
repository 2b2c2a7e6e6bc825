# quadruped_jump: the paper's Table I benchmark (bench/quadruped/README.md), every method of
# the table and IPOPT as the peer. Needs liburdfdom (the robot model) and IPOPT; the library
# headers need neither. Included from bench/CMakeLists.txt.
find_package(PkgConfig QUIET)
# Imported targets are visible in the directory that made them and below: look again here.
if(PkgConfig_FOUND)
  if(NOT TARGET PkgConfig::IPOPT)
    pkg_check_modules(IPOPT QUIET IMPORTED_TARGET ipopt)
  endif()
  if(NOT TARGET PkgConfig::URDFDOM)
    pkg_check_modules(URDFDOM QUIET IMPORTED_TARGET urdfdom)
  endif()
endif()
if(NOT TARGET PkgConfig::IPOPT OR NOT TARGET PkgConfig::URDFDOM)
  message(STATUS "quadruped_jump: needs IPOPT and urdfdom (coinor-libipopt-dev, liburdfdom-dev); not built")
  return()
endif()

add_executable(quadruped_jump quadruped_jump.cpp)
target_link_libraries(quadruped_jump PRIVATE cmc::cmc PkgConfig::IPOPT PkgConfig::URDFDOM)
target_compile_definitions(quadruped_jump PRIVATE
  CMC_VISION60_URDF="${CMAKE_CURRENT_SOURCE_DIR}/vision60.urdf")
cmc_warnings(quadruped_jump)

if(CMC_BUILD_TESTS)
  # The reduced jump (2 + 1 + 2 + 2 steps, 8 knots): the guess, then cmc's solve with every
  # iterate checked; the pass expression asks every iterate to be feasible below 1e-9.
  add_test(NAME quadruped_jump_reduced
    COMMAND quadruped_jump --steps 2,1,2,2 --solver cmc --max-iter 60
            --json ${CMAKE_CURRENT_BINARY_DIR}/jump_reduced.json)
  set_tests_properties(quadruped_jump_reduced PROPERTIES
    PASS_REGULAR_EXPRESSION "cmc: [A-Z_]+, .*max iterate violation [0-9.]+e-(1[0-9]|[2-9][0-9])")
endif()
