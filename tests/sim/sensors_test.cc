#include "sim/sensors.h"

#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>

#include <cmath>
#include <cstring>
#include <cstdio>
#include <string>
#include <vector>

#include "core/lane_map.h"
#include "core/scene.h"

using namespace cvla;

namespace {

// A straight two-way road along +x: the ego's lane (index 2 of E0) is centred on y = 0, a second
// eastbound lane at y = -3.2, one westbound lane at y = +3.2, sidewalks on both sides.
LaneMap straight_road() {
  LaneMap m;
  auto add = [&](const std::string& edge, int index, LaneKind kind, double y, double w, bool east) {
    Lane l;
    l.edge_id = edge;
    l.id = edge + "_" + std::to_string(index);
    l.index = index;
    l.kind = kind;
    l.width = w;
    l.shape = east ? Polyline({{-100, y}, {0, y}, {150, y}}) : Polyline({{150, y}, {0, y}, {-100, y}});
    m.add(l);
  };
  add("E0", 0, LaneKind::Sidewalk, -5.8, 2.0, true);
  add("E0", 1, LaneKind::Driving, -3.2, 3.2, true);
  add("E0", 2, LaneKind::Driving, 0.0, 3.2, true);
  add("-E0", 0, LaneKind::Sidewalk, 5.8, 2.0, false);
  add("-E0", 1, LaneKind::Driving, 3.2, 3.2, false);
  m.build();
  return m;
}

PrivilegedSnapshot base_snapshot() {
  PrivilegedSnapshot s;
  s.time = 12.5;
  s.ego.position = Vec2(0, 0);
  s.ego.yaw = 0;
  return s;
}

ActorState actor(ActorKind kind, Vec2 c, double yaw, double hl, double hw, ActorRole role = ActorRole::Background) {
  ActorState a;
  a.id = "a" + std::to_string(int(c.x() * 10)) + "_" + std::to_string(int(c.y() * 10));
  a.kind = kind;
  a.role = role;
  a.box = OrientedBox{c, yaw, hl, hw};
  return a;
}
ActorState car(Vec2 c, double yaw = 0) { return actor(ActorKind::Vehicle, c, yaw, 2.3, 0.95); }

struct Px {
  int b, g, r;
};
Px at(const Image& img, int col, int row) {
  const uint8_t* p = img.data.data() + (static_cast<size_t>(row) * img.width + col) * 3;
  return {p[0], p[1], p[2]};
}
bool is_vehicle(Px p) { return p.b > 60 && p.g < 0.55 * p.b && p.r < 0.3 * p.b; }
bool is_pedestrian(Px p) { return p.r > 80 && p.r > 1.5 * p.g && p.g > 1.5 * p.b; }
bool is_red(Px p) { return p.r > 170 && p.g < 90 && p.b < 90; }
bool is_green(Px p) { return p.g > 150 && p.r < 110 && p.b < 110; }
bool is_white(Px p) { return p.b > 200 && p.g > 200 && p.r > 200; }
bool is_asphalt(Px p) {
  return std::abs(p.b - p.g) < 12 && std::abs(p.g - p.r) < 12 && p.g > 55 && p.g < 110;
}
bool is_sky(Px p) { return p.b > 190 && p.b > p.r + 20; }

template <typename Pred>
int count(const Image& img, Pred pred, int c0 = 0, int c1 = -1, int r0 = 0, int r1 = -1) {
  if (c1 < 0) c1 = img.width;
  if (r1 < 0) r1 = img.height;
  int n = 0;
  for (int r = r0; r < r1; ++r)
    for (int c = c0; c < c1; ++c) n += pred(at(img, c, r)) ? 1 : 0;
  return n;
}

double mean_brightness(const Image& img) {
  double s = 0;
  for (uint8_t v : img.data) s += v;
  return s / img.data.size();
}

struct Fixture {
  LaneMap map = straight_road();
  SensorConfig cfg;
  SensorRenderer r{make_cfg()};
  Fixture() { r.set_map(&map); }
  static SensorConfig make_cfg() {
    SensorConfig c;
    c.rear_enabled = true;
    return c;
  }
  Image front(const PrivilegedSnapshot& s) const {
    Image img;
    r.render_camera(s, r.config().front, &img);
    return img;
  }
  Image rear(const PrivilegedSnapshot& s) const {
    Image img;
    r.render_camera(s, r.config().rear, &img);
    return img;
  }
};

}  // namespace

TEST(SensorCamera, OutputIsBgrOfConfiguredSize) {
  Fixture f;
  Image img = f.front(base_snapshot());
  EXPECT_EQ(img.width, 256);
  EXPECT_EQ(img.height, 128);
  EXPECT_EQ(img.channels, 3);
  EXPECT_EQ(img.data.size(), 256u * 128u * 3u);
}

TEST(SensorCamera, VehicleAheadInCentreBehindOnlyInRear) {
  Fixture f;
  auto s = base_snapshot();
  s.actors.push_back(car({15, 0}));
  Image img = f.front(s);
  EXPECT_GT(count(img, is_vehicle, 112, 144), 100);
  EXPECT_EQ(count(img, is_vehicle, 0, 80), 0);
  EXPECT_EQ(count(img, is_vehicle, 176, 256), 0);

  auto b = base_snapshot();
  b.actors.push_back(car({-15, 0}));
  EXPECT_EQ(count(f.front(b), is_vehicle), 0);
  Image rear = f.rear(b);
  EXPECT_GT(count(rear, is_vehicle, 112, 144), 100);
  // And the one ahead is not in the rear camera.
  EXPECT_EQ(count(f.rear(s), is_vehicle), 0);
}

TEST(SensorCamera, LeftOfEgoIsLeftInImage) {
  Fixture f;
  auto mean_col = [&](Vec2 p) {
    auto s = base_snapshot();
    s.actors.push_back(actor(ActorKind::Pedestrian, p, 0, 0.25, 0.25));
    Image img = f.front(s);
    double sum = 0;
    int n = 0;
    for (int r = 0; r < img.height; ++r)
      for (int c = 0; c < img.width; ++c)
        if (is_pedestrian(at(img, c, r))) sum += c, ++n;
    EXPECT_GT(n, 10) << "pedestrian at " << p.transpose() << " not visible";
    return n ? sum / n : -1.0;
  };
  EXPECT_LT(mean_col({12, 4}), 110);   // ego frame y > 0 is left
  EXPECT_GT(mean_col({12, -4}), 146);  // y < 0 is right
  // Still holds when the ego faces north: world -x is then to its left.
  Fixture g;
  auto s = base_snapshot();
  s.ego.yaw = kPi / 2;
  s.actors.push_back(actor(ActorKind::Pedestrian, {-4, 12}, 0, 0.25, 0.25));
  Image img = g.front(s);
  int left = count(img, is_pedestrian, 0, 128), right = count(img, is_pedestrian, 128, 256);
  EXPECT_GT(left, 10);
  EXPECT_EQ(right, 0);
}

TEST(SensorCamera, RoadBelowHorizonSkyAbove) {
  Fixture f;
  Image img = f.front(base_snapshot());
  // Horizon at v0 + f tan(pitch) = 64 - 107.4 * tan(8 deg) ~ row 49.
  for (int c = 0; c < 256; c += 16) {
    EXPECT_TRUE(is_sky(at(img, c, 5))) << c;
    EXPECT_TRUE(is_sky(at(img, c, 44))) << c;
  }
  EXPECT_FALSE(is_sky(at(img, 128, 54)));
  for (int r = 70; r < 128; r += 8) EXPECT_TRUE(is_asphalt(at(img, 128, r))) << r;
  // Lane markings at y = +-1.6 m: white pixels in the lower half, left and right of centre.
  EXPECT_GT(count(img, is_white, 0, 128, 64, 128), 10);
  EXPECT_GT(count(img, is_white, 128, 256, 64, 128), 10);
  // Without a map there is no asphalt, only terrain.
  SensorRenderer bare{SensorConfig{}};
  Image none;
  bare.render_camera(base_snapshot(), bare.config().front, &none);
  EXPECT_EQ(count(none, is_asphalt, 0, 256, 64, 128), 0);
}

TEST(SensorCamera, CentreLineBetweenOppositeDirectionsIsYellow) {
  Fixture f;
  Image img = f.front(base_snapshot());
  auto yellowish = [](Px p) { return p.r > 160 && p.g > 130 && p.b < 100; };
  // The centre line is at y = +1.6 (left of the ego).
  EXPECT_GT(count(img, yellowish, 0, 128, 60, 128), 10);
  EXPECT_EQ(count(img, yellowish, 128, 256, 60, 128), 0);
}

TEST(SensorCamera, BoxBesideAndBehindCameraIsClippedNotMirrored) {
  Fixture f;
  auto s = base_snapshot();
  // A long truck alongside on the left, reaching from behind the camera to 7 m ahead.
  s.actors.push_back(actor(ActorKind::Vehicle, {0, 3.2}, 0, 7.0, 1.2));
  Image img = f.front(s);
  EXPECT_GT(count(img, is_vehicle, 0, 64), 200);
  EXPECT_EQ(count(img, is_vehicle, 128, 256), 0);
}

TEST(SensorCamera, NightDarkerThanDay) {
  Fixture f;
  auto s = base_snapshot();
  s.actors.push_back(car({15, 0}));
  double day = mean_brightness(f.front(s));
  s.weather.sun_altitude = -20;
  Image night = f.front(s);
  double dark = mean_brightness(night);
  EXPECT_LT(dark, 0.6 * day);
  // The headlights light the road ahead: the bottom centre is brighter than the bottom corners.
  Px lit = at(night, 128, 118), side = at(night, 4, 118);
  EXPECT_GT(lit.g, side.g + 10);
}

TEST(SensorCamera, FogLowersContrastOfDistantActorMore) {
  Fixture f;
  auto empty = base_snapshot();
  auto s = base_snapshot();
  s.actors.push_back(car({10, -3.2}));  // near, right of centre
  s.actors.push_back(car({45, 3.2}));   // far, left of centre
  auto contrast = [&](const Weather& w, bool near) {
    auto a = s, b = empty;
    a.weather = b.weather = w;
    Image with = f.front(a), without = f.front(b);
    Image clear_with = f.front(s), clear_without = f.front(empty);
    double sum = 0;
    int n = 0;
    for (int r = 0; r < with.height; ++r)
      for (int c = near ? 150 : 0; c < (near ? 256 : 150); ++c) {
        Px p = at(clear_with, c, r), q = at(clear_without, c, r);
        if (p.b == q.b && p.g == q.g && p.r == q.r) continue;  // not an actor pixel
        Px x = at(with, c, r), y = at(without, c, r);
        sum += std::abs(x.b - y.b) + std::abs(x.g - y.g) + std::abs(x.r - y.r);
        ++n;
      }
    EXPECT_GT(n, 5);
    return n ? sum / n : 0.0;
  };
  Weather clear, fog;
  fog.fog_density = 60;
  double near_ratio = contrast(fog, true) / contrast(clear, true);
  double far_ratio = contrast(fog, false) / contrast(clear, false);
  EXPECT_LT(near_ratio, 1.0);
  EXPECT_LT(far_ratio, near_ratio - 0.2);
}

TEST(SensorCamera, DeterministicUnderEveryWeather) {
  Fixture f;
  auto s = base_snapshot();
  s.actors.push_back(car({15, 0}));
  s.actors.push_back(actor(ActorKind::Pedestrian, {12, 4}, 0, 0.25, 0.25));
  s.weather.precipitation = 80;
  s.weather.fog_density = 50;
  s.weather.sun_altitude = -10;
  Image a = f.front(s), b = f.front(s);
  EXPECT_EQ(a.data, b.data);
  Fixture g;  // another renderer, same bytes
  EXPECT_EQ(g.front(s).data, a.data);
  // The rain noise is seeded from the time: another instant gives other streaks.
  auto t = s;
  t.time += 0.05;
  EXPECT_NE(f.front(t).data, a.data);
  // Rain lowers contrast: the standard deviation of the image drops.
  auto sd = [](const Image& img) {
    double m = mean_brightness(img), v = 0;
    for (uint8_t x : img.data) v += (x - m) * (x - m);
    return std::sqrt(v / img.data.size());
  };
  auto dry = base_snapshot();
  dry.actors = s.actors;
  auto wet = dry;
  wet.weather.precipitation = 90;
  EXPECT_LT(sd(f.front(wet)), sd(f.front(dry)));
}

TEST(SensorCamera, SignalHeadColourByState) {
  Fixture f;
  auto s = base_snapshot();
  TrafficLightState l;
  l.id = "tl0";
  l.location = Vec2(15, -2.0);
  StopLine sl;
  sl.lane_id = "E0_2";
  sl.point = Vec2(14, 0);
  sl.forward = Vec2(1, 0);
  l.stop_lines.push_back(sl);
  l.color = SignalColor::Red;
  s.lights.push_back(l);
  Image red = f.front(s);
  EXPECT_GT(count(red, is_red), 8);
  EXPECT_EQ(count(red, is_green), 0);
  s.lights[0].color = SignalColor::Green;
  Image green = f.front(s);
  EXPECT_GT(count(green, is_green), 8);
  EXPECT_EQ(count(green, is_red), 0);
  // A red head stays red at night (the lamp is lit).
  s.lights[0].color = SignalColor::Red;
  s.weather.sun_altitude = -30;
  EXPECT_GT(count(f.front(s), is_red), 8);
}

TEST(SensorCamera, StopSignIsRed) {
  Fixture f;
  auto s = base_snapshot();
  StopSign st;
  st.id = "s0";
  st.location = Vec2(12, -2.5);
  s.stop_signs.push_back(st);
  auto stop_red = [](Px p) { return p.r > 120 && p.g < 70 && p.b < 70; };
  EXPECT_EQ(count(f.front(base_snapshot()), stop_red), 0);
  EXPECT_GT(count(f.front(s), stop_red, 128, 256), 8);
}

TEST(SensorCamera, NearActorOccludesFarOne) {
  Fixture f;
  auto base = base_snapshot();
  base.actors.push_back(car({12, 0}));
  // A 1 m prop 30 m ahead, straight behind the car: painter's order must hide it whatever the
  // order of the actor list.
  auto prop = actor(ActorKind::Static, {30, 0}, 0, 0.4, 0.4, ActorRole::Prop);
  auto s = base;
  s.actors.insert(s.actors.begin(), prop);
  EXPECT_EQ(f.front(s).data, f.front(base).data);
  s = base;
  s.actors.push_back(prop);
  EXPECT_EQ(f.front(s).data, f.front(base).data);
  // Without the car the prop is visible.
  auto alone = base_snapshot(), none = base_snapshot();
  alone.actors.push_back(prop);
  EXPECT_NE(f.front(alone).data, f.front(none).data);
}

TEST(SensorBev, EgoAndActorAtExpectedPixels) {
  Fixture f;
  auto s = base_snapshot();
  s.ego.position = Vec2(20, 0);  // the raster follows the ego
  s.actors.push_back(car({30, 0}));
  Image bev;
  f.r.render_bev(s, &bev);
  ASSERT_EQ(bev.width, 256);
  ASSERT_EQ(bev.height, 256);
  const double ppm = f.r.config().bev_ppm;
  Vec2 ego = f.r.bev_pixel(Vec2::Zero());
  EXPECT_DOUBLE_EQ(ego.x(), 128.0);
  EXPECT_DOUBLE_EQ(ego.y(), 40 * ppm);
  Px e = at(bev, 128, 160);
  EXPECT_TRUE(e.g > 200 && e.r < 120 && e.b < 120) << e.b << "," << e.g << "," << e.r;
  EXPECT_TRUE(is_vehicle(at(bev, 128, static_cast<int>(160 - 10 * ppm))));
  EXPECT_FALSE(is_vehicle(at(bev, 128, static_cast<int>(160 - 10 * ppm) + 12)));
  // Heading up: with the ego facing north an actor 10 m north is still straight above.
  auto n = base_snapshot();
  n.ego.yaw = kPi / 2;
  n.actors.push_back(car({0, 10}, kPi / 2));
  n.actors.push_back(car({-8, 0}, kPi / 2));  // west = ego's left = left of the raster
  Image bn;
  f.r.render_bev(n, &bn);
  EXPECT_TRUE(is_vehicle(at(bn, 128, 120)));
  EXPECT_TRUE(is_vehicle(at(bn, static_cast<int>(128 - 8 * ppm), 160)));
}

TEST(SensorBev, OverlaysFutureLightsAndPlan) {
  Fixture f;
  auto s = base_snapshot();
  auto a = car({10, 0});
  a.future.push_back(OrientedBox{{20, 0}, 0, 2.3, 0.95});
  s.actors.push_back(a);
  TrafficLightState l;
  StopLine sl;
  sl.point = Vec2(5, -3.2);
  l.stop_lines.push_back(sl);
  l.color = SignalColor::Red;
  s.lights.push_back(l);
  std::vector<Vec2> plan = {{2, 5}, {4, 5}};
  Image bev;
  f.r.render_bev(s, &bev, &plan);
  Vec2 lp = f.r.bev_pixel({5, -3.2});
  EXPECT_TRUE(is_red(at(bev, int(lp.x()), int(lp.y()))));
  Vec2 pp = f.r.bev_pixel({4, 5});
  EXPECT_TRUE(is_white(at(bev, int(pp.x()), int(pp.y()))));
  // The future box is an outline: its edge is drawn, its centre is not filled.
  Vec2 fc = f.r.bev_pixel({20, 0});
  EXPECT_FALSE(is_vehicle(at(bev, int(fc.x()), int(fc.y()))));
  Vec2 fe = f.r.bev_pixel({20 - 2.3, 0});
  Px edge = at(bev, int(fe.x()), int(std::lround(fe.y())));
  EXPECT_GT(edge.b, edge.r + 30);
}

TEST(SensorPng, WritesReadableFileAndReportsMissingDirectory) {
  Fixture f;
  auto s = base_snapshot();
  s.actors.push_back(car({15, 0}));
  Image img = f.front(s);
  std::string path = testing::TempDir() + "/cvla_sensors_front.png";
  Status st = SensorRenderer::write_png(img, path);
  ASSERT_TRUE(st.is_ok()) << st.message();
  cv::Mat back = cv::imread(path, cv::IMREAD_UNCHANGED);
  ASSERT_FALSE(back.empty());
  EXPECT_EQ(back.cols, img.width);
  EXPECT_EQ(back.rows, img.height);
  EXPECT_EQ(back.channels(), 3);
  EXPECT_EQ(0, std::memcmp(back.data, img.data.data(), img.data.size()));
  Image bev;
  f.r.render_bev(s, &bev);
  std::string bev_path = testing::TempDir() + "/cvla_sensors_bev.png";
  EXPECT_TRUE(SensorRenderer::write_png(bev, bev_path).is_ok());
  EXPECT_FALSE(cv::imread(bev_path).empty());
  std::remove(bev_path.c_str());

  Status bad = SensorRenderer::write_png(img, "/nonexistent-dir-cvla/sub/x.png");
  EXPECT_FALSE(bad.is_ok());
  EXPECT_FALSE(bad.message().empty());
  EXPECT_EQ(bad.message().find('\n'), std::string::npos);
  EXPECT_FALSE(SensorRenderer::write_png(Image{}, path).is_ok());
  std::remove(path.c_str());
}
