#include "tests/test_support.hpp"

#include <sys/wait.h>

#include <cmath>
#include <cstdlib>
#include <fstream>
#include <random>
#include <sstream>


namespace cohort::test {

using cohort::Table;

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

std::string slurp(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

int shell(const std::string& cmd) {
  const int rc = std::system(cmd.c_str());
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

Table relabel_standard(const Table& standard, const Table& result) {
  Table s = standard;
  for (auto& label : s.labels) {
    std::string name = label, quantity = "value";
    const LabelKey k = canonical_label(label);
    if (!k.quantity.empty()) {
      name = k.name;
      quantity = k.quantity;
    } else if (label.size() > 2 && label.compare(label.size() - 2, 2, "_u") == 0) {
      name = label.substr(0, label.size() - 2);
      quantity = "speed";
    }
    const int c = result.find(name, quantity);
    if (c >= 0) label = result.labels[c];
  }
  return s;
}

}  // namespace cohort::test
