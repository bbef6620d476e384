#pragma once
// Shared helpers for the tests: where ../shared/reference lives, temporary folders.
#include <gtest/gtest.h>

#include <filesystem>
#include <string>

namespace cohort::test {

/// ../shared/reference/opensim (or $COHORT_SHARED/reference/opensim).
std::filesystem::path reference_dir();
/// ../shared/reference/opensim46.
std::filesystem::path reference46_dir();
/// true when the reference data is there; tests that need it call REQUIRE_REFERENCE().
bool have_reference();
/// A fresh temporary folder, removed at exit.
std::filesystem::path temp_dir(const std::string& tag);

}  // namespace cohort::test

/// Skips the test by name when the OpenSim reference data is missing (never a silent pass).
#define REQUIRE_REFERENCE()                                                              \
  do {                                                                                   \
    if (!::cohort::test::have_reference())                                               \
      GTEST_SKIP() << "needs the OpenSim reference data, missing at "                    \
                   << ::cohort::test::reference_dir().string()                           \
                   << " (set COHORT_SHARED to the folder that holds reference/)";        \
  } while (0)
