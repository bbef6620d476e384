#pragma once
// SHA-256 (FIPS 180-4) of bytes and files: the identity of parameter sets, manifests and
// trial inputs in the results store.
#include <cstdint>
#include <string>
#include <string_view>

namespace cohort {

class Sha256 {
 public:
  Sha256();
  void update(const void* data, std::size_t n);
  void update(std::string_view s) { update(s.data(), s.size()); }
  /// Lower-case hex digest; the object is spent afterwards.
  std::string hex();

 private:
  void block(const unsigned char* p);
  std::uint32_t h_[8];
  unsigned char buf_[64];
  std::size_t used_ = 0;
  std::uint64_t bytes_ = 0;
};

std::string sha256(std::string_view data);
/// Digest of a file's bytes; throws InputError when it cannot be read.
std::string sha256_file(const std::string& path);

}  // namespace cohort
