#include "core/clock.h"

#include <ctime>

namespace cvla {

namespace {
std::string format_now(bool utc, const char* fmt) {
  std::time_t t = std::time(nullptr);
  std::tm tm{};
  if (utc) gmtime_r(&t, &tm);
  else localtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, fmt, &tm);
  return buf;
}
}  // namespace

std::string utc_now() { return format_now(true, "%Y-%m-%dT%H:%M:%SZ"); }
std::string local_now() { return format_now(false, "%Y-%m-%dT%H:%M:%S"); }

}  // namespace cvla
