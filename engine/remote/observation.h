// The observation and action messages of docs/remote_policy.md, from and to core types.
#pragma once
#include <optional>
#include <string>
#include <vector>

#include "core/route.h"
#include "core/scene.h"
#include "engine/remote/msgpack_numpy.h"
#include "engine/remote/policy_client.h"

namespace cvla::remote {

// A BGR (or any 3-channel) image resized to width x height by bilinear sampling at pixel centres
// (cv::INTER_LINEAR's mapping: a 2x downscale averages 2x2 blocks) and reordered to RGB, into
// `out` (height * width * 3 bytes). `src` must have 3 channels and a non-zero size.
void resize_bgr_to_rgb(const Image& src, int width, int height, std::vector<uint8_t>* out);

// What the observation says about the episode beside the frame.
struct EpisodeInfo {
  std::string suite, scenario_type;
  int route_index = -1;   // -1: unknown (then `route` carries only what is known)
  uint64_t seed = 0;
  const DenseRoute* route = nullptr;  // for global_plan on step 0; may be null
};

// Writes the observation map for `query` (0 on the first) into `w` (cleared first). Error when a
// camera the server asked for is missing from the frame ("camera 'rear' ... sim.rear").
Status encode_observation(const SensorFrame& frame, int query, const ServerInfo& server, const EpisodeInfo& ep,
                          Writer* w, std::vector<uint8_t>* scratch);

struct RemoteAction {
  std::optional<Control> control;
  std::optional<Plan> plan;
  std::string plan_text, critique;
};

// Validates one action map: either steer/throttle/brake or route (20 x 2) + speed (10 x 2), finite
// and in range, optional plan/critique text; `expect` (the metadata's action) restricts the kind.
// Every error is one line naming the key ("action.route: expected shape [20, 2], got [10, 2]").
Result<RemoteAction> decode_action(const msgpack::object& root, ActionKind expect);

}  // namespace cvla::remote
