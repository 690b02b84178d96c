// The ego's recent speeds for a critic that reads its motion (SensorFrame::past_speed,
// ModelConfig::speed_history): a window of the last ticks an agent has seen, filled into the frame
// the way the training data present it.
#pragma once
#include <deque>

#include "core/scene.h"

namespace cvla {

class PastSpeeds {
 public:
  // `standing_known` false (the dataset's way, the default): a past tick at which the ego had stood
  // still (speed < kStillSpeed) for more than kStillGrace s is unknown. The collection thins such
  // frames (sim.collect.still_every), so the dataset file finds no frame there and a critic
  // trained on it never saw "known, no motion" after a long stand. true: every remembered tick is known.
  explicit PastSpeeds(bool standing_known = false) : standing_known_(standing_known) {}

  // Call once per agent step, in step order.
  void remember(const SensorFrame& f);
  // `f` with past_speed / past_speed_known set from the remembered ticks (k + 1) * kPastSpeedTicks
  // before f.step; a tick not remembered (the route's start, a skipped step) stays unknown.
  SensorFrame fill(const SensorFrame& f) const;
  void clear();

 private:
  struct Tick {
    int step = 0;
    double speed = 0.0;
    bool long_stand = false;  // stood for more than kStillGrace s at this tick
  };
  bool standing_known_;
  std::deque<Tick> ticks_;
  StillClock still_;
};

}  // namespace cvla
