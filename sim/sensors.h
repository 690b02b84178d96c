// Camera and bird's-eye sensors rendered from the privileged snapshot with OpenCV.
//
// The camera is a pinhole looking at a flat world: road surfaces and markings are ground
// polygons/lines (precomputed once per map in set_map), actors are 3-D boxes, signal heads and
// stop signs small props. Everything is culled against the range and the view frustum before it
// is projected, and polygons are clipped against the near plane and the frustum sides in camera
// space, so geometry that passes behind or beside the camera is cut, not distorted.
//
// Weather: night darkens everything except what the ego's headlights light on the road ahead and
// the lamps of signal heads; fog blends toward grey with depth (per pixel for the ground, per
// primitive for objects); rain lowers contrast and adds streaks. Any randomness is seeded from the
// snapshot time, so one snapshot always renders to the same bytes.
//
// Frames: ego frame x forward, y left (metres). Camera images are BGR, `width x height`.
#pragma once
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "core/geometry.h"
#include "core/lane_map.h"
#include "core/scene.h"
#include "core/status.h"

namespace cvla {

struct CameraConfig {
  int width = 256;
  int height = 128;
  double fov_deg = 100;         // horizontal field of view
  Vec2 mount = {1.3, 0.0};      // ego frame, m (x forward of the box centre, y left)
  double height_m = 1.6;        // above the ground
  double pitch_deg = -8;        // negative looks down
  double yaw_deg = 0;           // 180 for a rear camera
  double max_range = 80;        // nothing farther is drawn
};

struct SensorConfig {
  CameraConfig front;
  bool rear_enabled = false;
  CameraConfig rear = rear_default();
  int bev_size = 256;     // square raster, pixels
  double bev_range = 40;  // metres shown ahead of the ego
  double bev_ppm = 4;     // pixels per metre

  static CameraConfig rear_default() {
    CameraConfig c;
    c.mount = {-1.6, 0.0};
    c.yaw_deg = 180;
    return c;
  }
};

class SensorRenderer {
 public:
  explicit SensorRenderer(SensorConfig cfg);
  ~SensorRenderer();
  SensorRenderer(SensorRenderer&&) noexcept;
  SensorRenderer& operator=(SensorRenderer&&) noexcept;
  SensorRenderer(const SensorRenderer&) = delete;
  SensorRenderer& operator=(const SensorRenderer&) = delete;

  const SensorConfig& config() const { return cfg_; }

  // The static road: lane quads, sidewalks, marking lines, all in world coordinates and bucketed
  // in a grid for culling. The map must outlive the renderer's use of it; nullptr clears.
  void set_map(const LaneMap* map);

  // Front (and rear) camera of the snapshot's ego: pinhole projection of the ground plane and the
  // scene's objects. The road comes from set_map (the snapshot's `lanes` pointer is not read).
  // Camera configs equal to config().front / config().rear use tables precomputed in the
  // constructor; any other config is set up on the fly (slower).
  void render_camera(const PrivilegedSnapshot& s, const CameraConfig& cam, Image* out) const;

  // Bird's-eye raster for humans: ego-centred, heading up, ego at bev_pixel({0, 0}); optional plan
  // points (ego frame) drawn as dots.
  void render_bev(const PrivilegedSnapshot& s, Image* out,
                  const std::vector<Vec2>* plan_ego_frame = nullptr) const;

  // Where an ego-frame point (x forward, y left) lands in the BEV raster: (column, row), pixels,
  // not rounded. The ego centre is at column bev_size/2, row min(bev_range*bev_ppm, bev_size-1).
  Vec2 bev_pixel(const Vec2& p_ego) const;

  // Writes a 1-, 3- (BGR) or 4-channel image as PNG. Errors carry a one-line message.
  static Status write_png(const Image& img, const std::string& path);

  struct CameraModel;  // precomputed per camera config (sensors.cc)
  struct Road;         // precomputed per map (sensors.cc)

 private:
  SensorConfig cfg_;
  const LaneMap* map_ = nullptr;
  std::unique_ptr<Road> road_;
  std::unique_ptr<CameraModel> front_, rear_;
};

}  // namespace cvla
