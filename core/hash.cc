#include "core/hash.h"

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>

namespace cvla {

std::string hex64(uint64_t v) {
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(v));
  return buf;
}

Result<std::string> file_digest(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) return Status::error(path + ": no such file");
  std::ifstream in(path, std::ios::binary);
  if (!in) return Status::error(path + ": cannot read (" + std::strerror(errno) + ")");
  uint64_t h = 1469598103934665603ULL;  // fnv1a64's offset basis: chunks chain into one digest
  char buf[1 << 16];
  while (in) {
    in.read(buf, sizeof buf);
    h = fnv1a64(std::string_view(buf, static_cast<size_t>(in.gcount())), h);
  }
  if (in.bad()) return Status::error(path + ": read error");
  return "fnv1a64:" + hex64(h);
}

}  // namespace cvla
