// `cruise`: the baseline agent. Follows the route centreline (optionally at a lateral offset) at a
// fixed target speed with PID control and reacts to nothing: a real lower bound.
//
// Settings (agent.<key>=<value>): speed (m/s, default 8), offset (m, left positive, default 0),
// offset_from / offset_to (route metres where the offset applies, default whole route),
// stop_at (route metre to stop at, default none), stop_before_junction (stop this many metres
// before the route's first junction instead), stop_for (s to stand there, default forever).
#pragma once
#include "core/agent.h"

namespace cvla {

struct PidGains {
  double kp = 0, ki = 0, kd = 0;
};

// A discrete PID with a bounded integral (anti-windup).
class Pid {
 public:
  explicit Pid(PidGains g, double integral_limit = 5.0) : g_(g), limit_(integral_limit) {}
  double step(double error, double dt);
  void reset() { integral_ = 0, prev_ = 0, first_ = true; }

 private:
  PidGains g_;
  double limit_;
  double integral_ = 0, prev_ = 0;
  bool first_ = true;
};

class CruiseAgent : public Agent {
 public:
  std::string name() const override { return "cruise"; }
  Status setup(const AgentContext& ctx) override;
  Result<AgentOutput> step(const SensorFrame& frame, const PrivilegedSnapshot* priv) override;

 private:
  const DenseRoute* route_ = nullptr;
  double speed_ = 8.0, offset_ = 0.0, offset_from_ = -1e9, offset_to_ = 1e9;
  double stop_at_ = -1.0, stop_for_ = 1e9;
  double stopped_since_ = -1.0;
  bool stop_done_ = false;
  size_t index_ = 0;
  Pid speed_pid_{{0.6, 0.1, 0.05}};
  Pid lateral_pid_{{0.08, 0.01, 0.0}, 2.0};
  double last_time_ = -1.0;
};

}  // namespace cvla
