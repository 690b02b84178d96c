// `cruise`: the baseline agent. Follows the route centreline (optionally at a lateral offset) at a
// fixed target speed with PID control and reacts to nothing: a real lower bound.
//
// Settings: CruiseSettings below (`criticvla agents show cruise`).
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

// The cruise agent's settings (agent.<name>); the initialisers are the defaults.
struct CruiseSettings {
  double speed = 8.0;                  // target speed, m/s
  double offset = 0.0;                 // lateral offset from the centreline, m, left positive
  double offset_from = -1e9;           // route metres where the offset applies
  double offset_to = 1e9;
  double stop_at = -1.0;               // route metre to stop at (< 0: none)
  double stop_for = 1e9;               // seconds to stand there
  double stop_before_junction = -1.0;  // stop this many metres before the first junction (< 0: off)
  static const SettingsDecl<CruiseSettings>& decl();
};

class CruiseAgent : public Agent {
 public:
  std::string name() const override { return "cruise"; }
  const SettingsSchema& settings_schema() const override { return CruiseSettings::decl().schema(); }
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
