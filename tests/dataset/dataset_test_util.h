// Synthetic shards for the dataset tests: frames from criticdrive::synthetic_frame on a straight
// road with two same-direction lanes, an opposite lane and a sidewalk (so every EPAS kind is
// possible), random images, and temporary folders.
#pragma once
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <random>
#include <string>

#include "core/hash.h"
#include "engine/criticdrive/synthetic.h"
#include "engine/dataset/shard.h"

namespace cvla::dataset::testing {

namespace fs = std::filesystem;

inline std::string temp_dir(const std::string& name) {
  static int n = 0;
  fs::path p = fs::temp_directory_path() / ("cvla-dataset-" + std::to_string(::getpid()) + "-" + std::to_string(n++) + "-" + name);
  fs::remove_all(p);
  fs::create_directories(p);
  return p.string();
}

inline std::vector<Lane> straight_road() {
  std::vector<Lane> lanes;
  auto lane = [&](const std::string& id, int index, LaneKind kind, double y, bool forward, double width) {
    Lane l;
    l.id = id;
    l.edge_id = forward ? "E0" : "-E0";
    l.index = index;
    l.kind = kind;
    l.width = width;
    l.speed_limit = 13.89;
    std::vector<Vec2> pts;
    for (int k = 0; k <= 30; ++k) pts.emplace_back(forward ? -50.0 + 10 * k : 250.0 - 10 * k, y);
    l.shape = Polyline(pts);
    lanes.push_back(l);
  };
  lane("E0_0", 1, LaneKind::Driving, 0.0, true, 3.5);
  lane("E0_1", 2, LaneKind::Driving, 3.5, true, 3.5);
  lane("E0_s", 0, LaneKind::Sidewalk, -2.75, true, 2.0);
  lane("-E0_0", 0, LaneKind::Driving, 7.0, false, 3.5);
  return lanes;
}

inline Image random_image(uint64_t seed, int h = 64, int w = 128) {
  Image img;
  img.width = w;
  img.height = h;
  img.channels = 3;
  img.data.resize(static_cast<size_t>(w) * h * 3);
  std::mt19937_64 rng(seed);
  for (auto& b : img.data) b = static_cast<uint8_t>(rng() & 0xff);
  return img;
}

// A shard of `frames` synthetic frames of route `route` (suite "train", seed `seed`).
inline Shard synthetic_shard(int route, uint64_t seed, int frames, int actors = 6) {
  Shard s;
  s.info.suite = "train";
  s.info.route = route;
  s.info.seed = seed;
  s.info.route_key = route_key("train", route, seed, "");
  s.info.scenario_type = route % 2 ? "Accident" : "SignalizedJunctionLeftTurn";
  s.info.scenario_name = "test";
  s.info.weather_id = "1";
  s.info.ticks = frames * 5;
  s.info.route_end = "Completed";
  s.lanes = straight_road();
  for (int i = 0; i < frames; ++i) {
    uint64_t fs = splitmix64(seed * 1000003ULL + route * 1009ULL + i);
    FrameRecord f;
    f.step = 1 + 5 * i;
    f.time = 0.05 * f.step;
    f.image = random_image(fs);
    f.scene = criticdrive::synthetic_frame(fs, i % 4 == 3 ? 0 : actors);
    f.scene.rough = f.scene.expert;
    f.scene.lanes = nullptr;
    f.ego_pose = Pose2{Vec2(5.0 * i, 0.0), 0.0};
    f.scene.lane_pose = f.ego_pose;
    f.speed = f.scene.ego_speed;
    f.target_points = {Vec2(5, 0), Vec2(15, 0.5), Vec2(30, 1), Vec2(50, 2)};
    f.control = {0.01 * i, 0.3, 0.0};
    f.recovery = i % 5 == 0 ? 1.25 : -1.0;
    f.scene.traffic_light = i % 7 == 0 ? criticdrive::LightColor::Red : criticdrive::LightColor::None;
    f.scene.stop_sign = i % 11 == 0;
    s.frames.push_back(std::move(f));
  }
  s.info.frames = static_cast<int64_t>(s.frames.size());
  return s;
}

inline void expect_plan_eq(const Plan& a, const Plan& b, const std::string& what) {
  for (int i = 0; i < kRoutePoints; ++i) {
    ASSERT_EQ(a.route[i].x(), b.route[i].x()) << what << " route " << i;
    ASSERT_EQ(a.route[i].y(), b.route[i].y()) << what << " route " << i;
  }
  for (int i = 0; i < kSpeedPoints; ++i) {
    ASSERT_EQ(a.speed[i].x(), b.speed[i].x()) << what << " speed " << i;
    ASSERT_EQ(a.speed[i].y(), b.speed[i].y()) << what << " speed " << i;
  }
}

}  // namespace cvla::dataset::testing
