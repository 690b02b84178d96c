#include "engine/expert/idm.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "engine/expert/expert_config.h"

namespace cvla {
namespace expert {

double idm_comfortable_decel(double v) { return v > kIdmDecelSwitchSpeed ? kIdmDecelHighSpeed : kIdmDecelLowSpeed; }

double idm_free_accel(double v, double v0) {
  if (v0 < kMinSpeedForRatio) return v > kMinSpeedForRatio ? -std::numeric_limits<double>::infinity() : 0.0;
  return kIdmAccel * (1.0 - std::pow(std::max(v, 0.0) / v0, kIdmDelta));
}

double idm_accel(double v, double v0, double gap, double v_lead, const IdmParams& p) {
  if (gap <= 1e-3) return -std::numeric_limits<double>::infinity();
  const double b = idm_comfortable_decel(v);
  const double s_star = p.s0 + std::max(0.0, v * p.T + v * (v - v_lead) / (2.0 * std::sqrt(kIdmAccel * b)));
  const double interaction = kIdmAccel * (s_star / gap) * (s_star / gap);
  return idm_free_accel(v, v0) - interaction;
}

}  // namespace expert
}  // namespace cvla
