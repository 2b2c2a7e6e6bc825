# A project that uses an installed cmc: what a user's CMakeLists looks like. Built by .ci/run
# against `cmake --install build --prefix <prefix>`.
cmake_minimum_required(VERSION 3.16)
project(cmc_consumer LANGUAGES CXX)
find_package(cmc CONFIG REQUIRED)
add_executable(consumer main.cpp)
target_link_libraries(consumer PRIVATE cmc::cmc)
