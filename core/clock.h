// Wall-clock time as text, in one place.
#pragma once
#include <string>

namespace cvla {

// Now in UTC, ISO 8601 with a Z: "2026-12-25T14:05:09Z" (store timestamps, campaign plans).
std::string utc_now();
// Now in local time, ISO 8601 without a zone: "2026-12-25T15:05:09" (a record's wall_time, as
// Bench2Drive's leaderboard writes it).
std::string local_now();

}  // namespace cvla
