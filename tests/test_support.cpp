#include "tests/test_support.hpp"

#include <cstdlib>
#include <random>

namespace cohort::test {

static std::filesystem::path shared_root() {
  if (const char* env = std::getenv("COHORT_SHARED")) return env;
  return COHORT_SHARED_DIR;
}

std::filesystem::path reference_dir() { return shared_root() / "reference" / "opensim"; }
std::filesystem::path reference46_dir() { return shared_root() / "reference" / "opensim46"; }

bool have_reference() { return std::filesystem::exists(reference_dir() / "README.md"); }

std::filesystem::path temp_dir(const std::string& tag) {
  std::random_device rd;
  auto p = std::filesystem::temp_directory_path() /
           ("cohort-" + tag + "-" + std::to_string(rd()));
  std::filesystem::create_directories(p);
  return p;
}

}  // namespace cohort::test
