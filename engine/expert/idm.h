// The Intelligent Driver Model as PDM-Lite uses it: one acceleration per obstacle, the expert
// takes the minimum. Values in engine/expert/expert_config.h.
#pragma once

namespace cvla {
namespace expert {

struct IdmParams {
  double s0 = 4.0;  // m, minimum gap
  double T = 0.25;  // s, time headway
};

// Acceleration of the free-road term alone: a (1 - (v / v0)^delta).
double idm_free_accel(double v, double v0);
// Full IDM acceleration toward an obstacle `gap` metres ahead moving at `v_lead` (m/s).
double idm_accel(double v, double v0, double gap, double v_lead, const IdmParams& p);
// b for the ego speed (PDM-Lite switches at 6.02 m/s).
double idm_comfortable_decel(double v);

}  // namespace expert
}  // namespace cvla
