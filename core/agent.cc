#include "core/agent.h"

namespace cvla {

const SettingsSchema& Agent::settings_schema() const {
  static const SettingsSchema none("an agent without settings", "agent.");
  return none;
}

}  // namespace cvla
