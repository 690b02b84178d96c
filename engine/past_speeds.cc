#include "engine/past_speeds.h"

namespace cvla {

void PastSpeeds::remember(const SensorFrame& f) {
  still_.update(f.time, f.speed);
  ticks_.push_back({f.step, f.speed, still_.long_stand(f.time)});
  while (ticks_.size() > 2 * kPastSpeedTicks + 1) ticks_.pop_front();
}

SensorFrame PastSpeeds::fill(const SensorFrame& f) const {
  SensorFrame out = f;
  for (size_t k = 0; k < 2; ++k) {
    const int want = f.step - kPastSpeedTicks * static_cast<int>(k + 1);
    out.past_speed[k] = 0.0, out.past_speed_known[k] = false;
    for (const Tick& t : ticks_)
      if (t.step == want && (standing_known_ || !t.long_stand)) out.past_speed[k] = t.speed, out.past_speed_known[k] = true;
  }
  return out;
}

void PastSpeeds::clear() {
  ticks_.clear();
  still_.reset();
}

}  // namespace cvla
