// tests/main.cpp - Catch2's main, in its own translation unit so the test files compile fast.
#define CATCH_CONFIG_MAIN
#include <catch2/catch.hpp>
