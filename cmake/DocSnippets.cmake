# cmake/DocSnippets.cmake: the docs-that-build test. Every ```cpp block of README.md and
# docs/*.md is compiled, and the complete programs among them are run, so that an example cannot
# drift from the API (scripts/check_doc_snippets.py says how blocks are classified).
#
# Include it from the top-level CMakeLists.txt after enable_testing() and the cmc / cmc::nlopt
# targets. Two tests, label doc_snippets:
#   doc_snippets.build  builds the target cmc_doc_snippets (one generated translation unit
#                       holding every snippet, each in its own namespace, compiled at -O0)
#   doc_snippets.run    runs every program snippet; fails when one returns non-zero
# The target is part of the default build (a drifted doc fails the build of the tests, and the
# doc_snippets.build test with it); its cost is one -O0 compile, about 3 minutes of CPU.
# CMC_DOC_SNIPPETS=OFF leaves it out.
# `ctest -LE doc_snippets` skips it (the sanitizer build has nothing to add here).

if(NOT CMC_BUILD_TESTS)
  return()
endif()
option(CMC_DOC_SNIPPETS "Compile and run the C++ snippets of README.md and docs/ as a test" ON)
if(NOT CMC_DOC_SNIPPETS)
  return()
endif()
find_package(Python3 COMPONENTS Interpreter QUIET)
if(NOT Python3_Interpreter_FOUND)
  message(STATUS "cmc: python3 not found, the doc_snippets test is off")
  return()
endif()

get_filename_component(cmc_doc_root "${CMAKE_CURRENT_LIST_DIR}/.." ABSOLUTE)
file(GLOB cmc_doc_markdown CONFIGURE_DEPENDS "${cmc_doc_root}/docs/*.md")
list(APPEND cmc_doc_markdown "${cmc_doc_root}/README.md")
set(cmc_doc_source "${CMAKE_CURRENT_BINARY_DIR}/doc_snippets/doc_snippets.cpp")
# Regenerated when a page or the script changes (the script rewrites the file only when its text
# changes, so an edit outside the code blocks does not recompile).
add_custom_command(OUTPUT "${cmc_doc_source}"
  COMMAND "${Python3_EXECUTABLE}" "${cmc_doc_root}/scripts/check_doc_snippets.py" generate
          "${cmc_doc_source}" --root "${cmc_doc_root}"
  DEPENDS "${cmc_doc_root}/scripts/check_doc_snippets.py" ${cmc_doc_markdown}
  COMMENT "Extracting the C++ snippets of README.md and docs/"
  VERBATIM)

# Part of the default build: compiled beside the other targets by `make -j2` it costs half its
# time in wall clock, where built by its test it ran alone while the other tests were done.
add_executable(cmc_doc_snippets "${cmc_doc_source}")
target_link_libraries(cmc_doc_snippets PRIVATE cmc::cmc)
# A snippet that needs NLopt (SlsqpProjection) is compiled only when NLopt is there.
if(TARGET cmc::nlopt)
  target_link_libraries(cmc_doc_snippets PRIVATE cmc::nlopt)
  target_compile_definitions(cmc_doc_snippets PRIVATE CMC_DOC_SNIPPETS_HAVE_NLOPT=1)
else()
  target_compile_definitions(cmc_doc_snippets PRIVATE CMC_DOC_SNIPPETS_HAVE_NLOPT=0)
endif()
# -O0 whatever the build type (the last -O wins): the snippets are checked, not timed, and
# optimizing Eigen-heavy code is most of a compile's CPU time. No -g: smaller, faster.
target_compile_options(cmc_doc_snippets PRIVATE $<$<CXX_COMPILER_ID:GNU,Clang,AppleClang>:-O0 -g0>)

add_test(NAME doc_snippets.build
  COMMAND "${CMAKE_COMMAND}" --build "${CMAKE_BINARY_DIR}" --target cmc_doc_snippets)
set_tests_properties(doc_snippets.build PROPERTIES
  FIXTURES_SETUP cmc_doc_snippets LABELS doc_snippets)
add_test(NAME doc_snippets.run COMMAND $<TARGET_FILE:cmc_doc_snippets>)
set_tests_properties(doc_snippets.run PROPERTIES
  FIXTURES_REQUIRED cmc_doc_snippets LABELS doc_snippets)
