# chain_trajectory: the planar-chain benchmark (docs/chain.md), with IPOPT as
# the peer. Built only when pkg-config finds IPOPT (Debian: coinor-libipopt-dev); the library
# headers never need it. Included from bench/CMakeLists.txt with add_subdirectory(chain).
find_package(PkgConfig QUIET)
if(PkgConfig_FOUND AND NOT IPOPT_FOUND)
  pkg_check_modules(IPOPT QUIET IMPORTED_TARGET ipopt)
endif()
if(NOT IPOPT_FOUND)
  message(STATUS "chain_trajectory: IPOPT not found (coinor-libipopt-dev); not built")
  return()
endif()

add_executable(chain_trajectory chain_trajectory.cpp)
# PkgConfig::IPOPT brings /usr/include/coin (as a system directory: IPOPT's own headers are
# not -Wextra clean) and -DHAVE_CSTDDEF, which IPOPT 3.11's headers expect.
target_link_libraries(chain_trajectory PRIVATE cmc::cmc PkgConfig::IPOPT)
cmc_warnings(chain_trajectory)
message(STATUS "chain_trajectory: enabled (IPOPT ${IPOPT_VERSION})")

if(CMC_BUILD_TESTS)
  # A smoke run: the smallest chain of the scaling table, solved to tol 1e-8 (about a second).
  add_test(NAME chain_trajectory_ipopt
    COMMAND chain_trajectory --links 5 --knots 10 --solver ipopt
            --json ${CMAKE_CURRENT_BINARY_DIR}/chain_5_10.json)
  # cmc's sparse LM on the same chain (399 iterations, 0.4 s on 2026-12-24); exit code 0 only
  # at CONVERGENCE. The pass expression also asks every iterate to be feasible below 1e-9.
  add_test(NAME chain_trajectory_cmc
    COMMAND chain_trajectory --links 5 --knots 10 --solver cmc
            --json ${CMAKE_CURRENT_BINARY_DIR}/chain_5_10_cmc.json)
  set_tests_properties(chain_trajectory_cmc PROPERTIES
    PASS_REGULAR_EXPRESSION "cmc: CONVERGENCE.*max iterate violation [0-9.]+e-(1[0-9]|[2-9][0-9])")
endif()
