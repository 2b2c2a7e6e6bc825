// The one Catch2 main translation unit (it is the slowest file to compile; keep it alone).
#define CATCH_CONFIG_MAIN
#include <catch2/catch.hpp>
