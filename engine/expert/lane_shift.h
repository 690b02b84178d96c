// Lane shifts: when static obstacles (props, parked or broken-down cars, an accident site,
// slow cyclists) block the ego's lane, or oncoming cars cut into it, the expert moves its path sideways around them — into the
// adjacent same-direction lane when it is free, into the oncoming lane only when the whole
// overtake span is clear of oncoming traffic — and back once past. It also moves aside for an
// emergency vehicle coming from behind. Decisions persist across steps (a committed overtake is
// driven through).
#pragma once
#include <optional>
#include <string>
#include <vector>

#include "core/lane_map.h"
#include "core/route.h"
#include "core/scene.h"
#include "engine/expert/local_path.h"

namespace cvla {
namespace expert {

struct ShiftInput {
  const DenseRoute* route = nullptr;
  const LaneMap* lanes = nullptr;  // may be null: no lane shifts then
  const EgoState* ego = nullptr;
  const std::vector<ActorState>* actors = nullptr;
  const LocalPath* base = nullptr;  // the unshifted route around the ego
  double ego_route_s = 0.0;        // route arc length of the ego centre
  double ego_lateral = 0.0;        // ego centre left of the route (m)
  double target_speed = 8.0;       // cruise target (m/s)
  double time = 0.0;               // s, the snapshot's time
};

struct ShiftDecision {
  std::vector<LateralShift> shifts;    // the active shift, if any
  std::optional<double> wait_route_s;  // a blocking site starts here (route s): wait well behind it
  std::string wait_id;                 // first obstacle of that site
  double speed_cap = 1e9;              // m/s while overtaking
  std::string reason;                  // why each candidate was turned down (debugging)
  std::string state = "none";  // none | blocked | nudge | keep_right | shift_same | shift_oncoming | ev_yield | ev_no_lane
};

// True when the actor may be passed by a lane shift (a static obstacle or a slow scenario cyclist).
bool is_passable_obstacle(const ActorState& a, double target_speed);

class LaneShiftPlanner {
 public:
  ShiftDecision update(const ShiftInput& in);
  bool active() const { return active_.has_value(); }
  void reset() {
    active_.reset();
    blocked_wait_ = 0.0;
    last_time_ = -1.0;
  }

 private:
  ShiftDecision decide(const ShiftInput& in);
  double blocked_wait_ = 0.0;  // s standing behind a blocked site
  double last_time_ = -1.0;
  struct Active {
    LateralShift shift;
    bool oncoming = false;
    bool nudge = false;
    bool keep_right = false;
    bool ev = false;
    std::string ev_id;
    double lane_width = 3.5;
    double site_start = 0.0;  // route s of the site's first obstacle
    bool hurried = false;     // the way back was cut short for oncoming traffic
  };
  std::optional<Active> active_;
};

}  // namespace expert
}  // namespace cvla
