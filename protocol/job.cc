#include "protocol/job.h"

#include <string>

namespace cvla::proto {

std::string job_id(int64_t run_id, int route) { return std::to_string(run_id) + ":" + std::to_string(route); }

bool parse_job_id(const std::string& id, int64_t* run_id, int* route) {
  auto colon = id.find(':');
  if (colon == std::string::npos || colon == 0 || colon + 1 >= id.size() || id.size() > 40) return false;
  try {
    size_t a = 0, b = 0;
    long long r = std::stoll(id.substr(0, colon), &a);
    long long k = std::stoll(id.substr(colon + 1), &b);
    if (a != colon || b != id.size() - colon - 1 || r < 0 || k < 0 || k > INT32_MAX) return false;
    *run_id = r;
    *route = static_cast<int>(k);
    return true;
  } catch (...) {
    return false;
  }
}

}  // namespace cvla::proto
