// CriticDrive frame shards: what one collection route job writes (the expert's frames of one
// route, everything the annotator needs later) and what `criticvla dataset build` reads. One HDF5
// file per job, `<dir>/<suite>_r<route>_s<seed>[_<variant>].h5`, written to a temporary name,
// fsync'ed and renamed, so the final name only ever holds a complete file. The layout is
// docs/criticdrive_format.md; in short (N frames, M actor rows, L lanes, P lane points):
//
//   /                 attributes: format = "criticdrive-frames", version = 1, suite, route, seed,
//                     variant, route_key, scenario_type, scenario_name, town, weather_id, agent,
//                     code_version, project_version, settings (JSON), collect_every,
//                     collect_perturb, collect_still_every, perturbations, ticks, route_end,
//                     frames (N), actors (M),
//                     image_height, image_width
//   /frames/step            int32   [N]         world tick (20 Hz) of the frame
//   /frames/time            float64 [N]         s
//   /frames/image           uint8   [N,H,W,3]   front camera at the model's input size, BGR
//                                               (INTER_AREA from the camera); chunk = 1 frame, deflate
//   /frames/speed           float32 [N]         SensorFrame::speed, m/s
//   /frames/target_points   float32 [N,4,2]     ego frame, nearest first (SensorFrame)
//   /frames/expert_route    float32 [N,20,2]    the expert plan (AgentOutput::plan), ego frame
//   /frames/expert_speed    float32 [N,10,2]
//   /frames/ego_speed       float32 [N]         the critic's inputs (input_from_snapshot) ...
//   /frames/ego_half_size   float32 [N,2]       half length, half width
//   /frames/wheelbase       float32 [N]
//   /frames/speed_limit     float32 [N]
//   /frames/traffic_light   uint8   [N]         0 none, 1 red, 2 yellow, 3 green
//   /frames/stop_sign       uint8   [N]         an active, unserved stop sign ahead
//   /frames/weather         float64 [N,7]       cloudiness, precipitation, puddles, wetness, wind,
//                                               sun_altitude, fog_density
//   /frames/weather_preset  int32   [N]
//   /frames/ego_pose        float64 [N,3]       world x, y, yaw (for the lane map)
//   /frames/control         float32 [N,3]       steer, throttle, brake applied at the frame
//   /frames/recovery        float32 [N]         s since the last control perturbation ended, -1 none
//   /frames/actor_first     int64   [N]         first row of the frame's actors in /actors
//   /frames/actor_count     int32   [N]
//   /actors/id              string  [M]
//   /actors/class           uint8   [M]         0 vehicle, 1 pedestrian, 2 bicycle, 3 static
//   /actors/dynamic         uint8   [M]
//   /actors/half_size       float32 [M,2]
//   /actors/now             float32 [M,3]       ego frame x, y, yaw at t = 0
//   /actors/future          float32 [M,10,3]    at t = 0.25 .. 2.5 s (ground truth)
//   /map/lane_id, /map/edge_id string [L]; /map/index int32 [L]; /map/kind uint8 [L] (0 driving,
//   1 sidewalk, 2 parking, 3 bike); /map/in_junction uint8 [L]; /map/width, /map/speed_limit
//   float64 [L]; /map/point_first int64 [L], /map/point_count int32 [L]; /map/points float64 [P,2]
//                     the route's whole lane map (world frame), once per shard: the rule-violation
//                     flag and the lane-deviation zones are computed from it offline, exactly.
//
// Plans, actors and the critic's scalars are stored as float32: a frame read back equals the frame
// written with those fields rounded to float (quantize_frame()).
#pragma once
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "core/lane_map.h"
#include "core/scene.h"
#include "core/status.h"
#include "engine/criticdrive/critic.h"

namespace cvla::dataset {

constexpr const char* kShardFormat = "criticdrive-frames";
constexpr int kShardVersion = 1;
constexpr int kTargetPoints = 4;  // SensorFrame::target_points (5, 15, 30, 50 m ahead)
constexpr int kWeatherColumns = 7;

// One kept expert frame.
struct FrameRecord {
  int step = 0;       // world tick
  double time = 0.0;  // s
  Image image;        // image_height x image_width x 3, BGR
  double speed = 0.0;
  std::vector<Vec2> target_points;  // kTargetPoints, ego frame
  // input_from_snapshot(snapshot, plan, plan): scene.expert (== scene.rough) is the expert plan,
  // scene.lanes is null (the shard's lane map replaces it: Shard::lane_map()).
  criticdrive::CriticInput scene;
  Pose2 ego_pose;  // world
  Control control;
  double recovery = -1.0;
  const Plan& expert() const { return scene.expert; }
};

struct ShardInfo {
  std::string suite;
  int route = 0;
  uint64_t seed = 0;
  std::string variant;    // short hash of the job's non-collection settings, "" when none
  std::string route_key;  // "<suite>/<route>/seed<seed>[/<variant>]"
  std::string scenario_type, scenario_name, town, weather_id;
  std::string agent = "expert";
  std::string code_version;  // git describe (written by write_shard when empty)
  std::string settings = "{}";  // the job's settings as JSON
  int every = 5;            // ticks between kept frames
  double perturb = 0.0;     // control perturbations per second (probability rate)
  int still_every = 0;      // ticks between kept frames while standing still (0: off)
  int perturbations = 0;    // how many happened
  int ticks = 0;            // the route's ticks
  std::string route_end;    // the record's status, e.g. "Completed"
  int image_height = 64, image_width = 128;
  int64_t frames = 0, actors = 0;  // filled by read_shard_info / write_shard
};

struct Shard {
  ShardInfo info;
  std::vector<Lane> lanes;  // the route's lane map (world frame)
  std::vector<FrameRecord> frames;
  // The lane map rebuilt from `lanes` (built on first use).
  const LaneMap& lane_map() const;

 private:
  mutable std::shared_ptr<LaneMap> map_;
};

// "<suite>_r<route>_s<seed>[_<variant>].h5"
std::string shard_file_name(const std::string& suite, int route, uint64_t seed, const std::string& variant);
// "<suite>/<route>/seed<seed>[/<variant>]" and the split unit "<suite>/<route>".
std::string route_key(const std::string& suite, int route, uint64_t seed, const std::string& variant);

struct WriteHooks {
  // Called after the temporary file is complete and synced, before the rename (tests: crash here).
  std::function<void(const std::string& tmp_path)> before_rename;
};

// Writes `shard` to `path` atomically (temporary "<path>.tmp.<pid>", fsync, rename, fsync of the
// folder). Images must all be info.image_height x info.image_width x 3; target points kTargetPoints.
Status write_shard(const std::string& path, const Shard& shard, const WriteHooks& hooks = {});
// Reads and validates (format, version, every shape and count); one-line errors naming the file.
Result<Shard> read_shard(const std::string& path);
// The root attributes only (cheap: no frames read).
Result<ShardInfo> read_shard_info(const std::string& path);

// The frame as it reads back: every float32 field rounded to float.
void quantize_frame(FrameRecord* f);

}  // namespace cvla::dataset
