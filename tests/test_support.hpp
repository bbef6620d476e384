#pragma once
// Shared helpers for the tests: where ../shared/reference lives, temporary folders.
#include <gtest/gtest.h>

#include <filesystem>
#include <string>
#include <vector>

#include "solvers/table.hpp"

namespace cohort::test {

/// ../shared/reference/opensim (or $COHORT_SHARED/reference/opensim).
std::filesystem::path reference_dir();
/// ../shared/reference/opensim46.
std::filesystem::path reference46_dir();
/// true when the reference data is there; tests that need it call REQUIRE_REFERENCE().
bool have_reference();
/// A fresh temporary folder, removed at exit.
std::filesystem::path temp_dir(const std::string& tag);
/// A file's bytes ("" when it cannot be read).
std::string slurp(const std::filesystem::path& p);
/// Runs a shell command; its exit code (-1 when it did not exit).
int shell(const std::string& cmd);

using cohort::ColumnRms;       // solvers/table.hpp
using cohort::compare_columns;
/// A states standard's 3.x labels (`BIClong.activation`, `r_elbow_flex_u`, bare coordinate
/// names) renamed to the result's 4.x state paths for the same quantity, so compare_columns
/// pairs them.
cohort::Table relabel_standard(const cohort::Table& standard, const cohort::Table& result);

}  // namespace cohort::test

/// Skips the test by name when the OpenSim reference data is missing (never a silent pass).
#define REQUIRE_REFERENCE()                                                              \
  do {                                                                                   \
    if (!::cohort::test::have_reference())                                               \
      GTEST_SKIP() << "needs the OpenSim reference data, missing at "                    \
                   << ::cohort::test::reference_dir().string()                           \
                   << " (set COHORT_SHARED to the folder that holds reference/)";        \
  } while (0)
