// Frame shards: exact round trip, atomic replacement (a crash before the rename leaves the previous
// file), and one-line errors naming the file for wrong format, version and shapes.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fstream>

#include "engine/dataset/h5.h"
#include "engine/dataset/shard.h"
#include "tests/dataset/dataset_test_util.h"

using namespace cvla;
using namespace cvla::dataset;
using namespace cvla::dataset::testing;

namespace {

void expect_frame_eq(const FrameRecord& a, const FrameRecord& b, int i) {
  SCOPED_TRACE("frame " + std::to_string(i));
  EXPECT_EQ(a.step, b.step);
  EXPECT_EQ(a.time, b.time);
  EXPECT_EQ(a.image.width, b.image.width);
  EXPECT_EQ(a.image.height, b.image.height);
  EXPECT_EQ(a.image.data, b.image.data);
  EXPECT_EQ(a.speed, b.speed);
  ASSERT_EQ(a.target_points.size(), b.target_points.size());
  for (size_t k = 0; k < a.target_points.size(); ++k) EXPECT_EQ(a.target_points[k], b.target_points[k]);
  expect_plan_eq(a.scene.expert, b.scene.expert, "expert");
  expect_plan_eq(a.scene.rough, b.scene.rough, "rough");
  EXPECT_EQ(a.scene.ego_speed, b.scene.ego_speed);
  EXPECT_EQ(a.scene.ego_half_length, b.scene.ego_half_length);
  EXPECT_EQ(a.scene.ego_half_width, b.scene.ego_half_width);
  EXPECT_EQ(a.scene.wheelbase, b.scene.wheelbase);
  EXPECT_EQ(a.scene.speed_limit, b.scene.speed_limit);
  EXPECT_EQ(a.scene.traffic_light, b.scene.traffic_light);
  EXPECT_EQ(a.scene.stop_sign, b.scene.stop_sign);
  const Weather &wa = a.scene.weather, &wb = b.scene.weather;
  EXPECT_EQ(wa.preset, wb.preset);
  EXPECT_EQ(wa.cloudiness, wb.cloudiness);
  EXPECT_EQ(wa.precipitation, wb.precipitation);
  EXPECT_EQ(wa.puddles, wb.puddles);
  EXPECT_EQ(wa.wetness, wb.wetness);
  EXPECT_EQ(wa.wind, wb.wind);
  EXPECT_EQ(wa.sun_altitude, wb.sun_altitude);
  EXPECT_EQ(wa.fog_density, wb.fog_density);
  EXPECT_EQ(a.ego_pose.p, b.ego_pose.p);
  EXPECT_EQ(a.ego_pose.yaw, b.ego_pose.yaw);
  EXPECT_EQ(a.control.steer, b.control.steer);
  EXPECT_EQ(a.control.throttle, b.control.throttle);
  EXPECT_EQ(a.control.brake, b.control.brake);
  EXPECT_EQ(a.recovery, b.recovery);
  ASSERT_EQ(a.scene.actors.size(), b.scene.actors.size());
  for (size_t k = 0; k < a.scene.actors.size(); ++k) {
    const auto &x = a.scene.actors[k], &y = b.scene.actors[k];
    EXPECT_EQ(x.id, y.id);
    EXPECT_EQ(x.cls, y.cls);
    EXPECT_EQ(x.dynamic, y.dynamic);
    EXPECT_EQ(x.half_length, y.half_length);
    EXPECT_EQ(x.half_width, y.half_width);
    EXPECT_EQ(x.now.p, y.now.p);
    EXPECT_EQ(x.now.yaw, y.now.yaw);
    for (int t = 0; t < kSpeedPoints; ++t) {
      EXPECT_EQ(x.future[t].p, y.future[t].p);
      EXPECT_EQ(x.future[t].yaw, y.future[t].yaw);
    }
  }
}

// Rewrites one root attribute or replaces one dataset of a written file (HDF5 C API).
void set_string_attr(const std::string& path, const char* name, const std::string& value) {
  std::lock_guard<std::recursive_mutex> g(h5::lock());
  hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
  ASSERT_GE(f, 0);
  ASSERT_TRUE(h5::set_attr(f, name, value, path));
  H5Fclose(f);
}

void set_int_attr(const std::string& path, const char* name, int64_t value) {
  std::lock_guard<std::recursive_mutex> g(h5::lock());
  hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
  ASSERT_GE(f, 0);
  ASSERT_TRUE(h5::set_attr(f, name, value, path));
  H5Fclose(f);
}

void replace_float_dataset(const std::string& path, const char* name, const h5::Shape& row, hsize_t rows) {
  std::lock_guard<std::recursive_mutex> g(h5::lock());
  hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
  ASSERT_GE(f, 0);
  ASSERT_GE(H5Ldelete(f, name, H5P_DEFAULT), 0);
  hsize_t per = 1;
  for (hsize_t d : row) per *= d;
  std::vector<float> data(rows * per, 0.5f);
  ASSERT_TRUE(h5::write<float>(f, name, row, data, h5::Layout{}, path));
  H5Fclose(f);
}

bool one_line(const std::string& s) { return !s.empty() && s.find('\n') == std::string::npos; }

}  // namespace

TEST(Shard, RoundTripIsExact) {
  std::string dir = temp_dir("roundtrip");
  Shard s = synthetic_shard(3, 7, 9);
  s.info.variant = "abcd1234";
  s.info.perturb = 0.25;
  s.info.perturbations = 4;
  s.info.still_every = 40;
  s.info.settings = R"({"sim.collect.dir":"x"})";
  std::string path = dir + "/" + shard_file_name("train", 3, 7, "abcd1234");
  EXPECT_EQ(shard_file_name("train", 3, 7, "abcd1234"), "train_r3_s7_abcd1234.h5");
  EXPECT_EQ(shard_file_name("train", 3, 7, ""), "train_r3_s7.h5");
  ASSERT_TRUE(write_shard(path, s));
  auto r = read_shard(path);
  ASSERT_TRUE(r) << r.message();
  const ShardInfo& i = r->info;
  EXPECT_EQ(i.suite, "train");
  EXPECT_EQ(i.route, 3);
  EXPECT_EQ(i.seed, 7u);
  EXPECT_EQ(i.variant, "abcd1234");
  EXPECT_EQ(i.route_key, "train/3/seed7");
  EXPECT_EQ(i.scenario_type, s.info.scenario_type);
  EXPECT_EQ(i.settings, s.info.settings);
  EXPECT_EQ(i.perturb, 0.25);
  EXPECT_EQ(i.perturbations, 4);
  EXPECT_EQ(i.still_every, 40);
  EXPECT_EQ(i.ticks, 45);
  EXPECT_EQ(i.route_end, "Completed");
  EXPECT_EQ(i.frames, 9);
  EXPECT_EQ(i.image_height, 64);
  EXPECT_EQ(i.image_width, 128);
  EXPECT_FALSE(i.code_version.empty());
  ASSERT_EQ(r->frames.size(), s.frames.size());
  for (size_t k = 0; k < s.frames.size(); ++k) {
    FrameRecord want = s.frames[k];
    quantize_frame(&want);
    expect_frame_eq(want, r->frames[k], static_cast<int>(k));
  }
  // The lane map: float64, exact.
  ASSERT_EQ(r->lanes.size(), s.lanes.size());
  for (size_t k = 0; k < s.lanes.size(); ++k) {
    EXPECT_EQ(r->lanes[k].id, s.lanes[k].id);
    EXPECT_EQ(r->lanes[k].edge_id, s.lanes[k].edge_id);
    EXPECT_EQ(r->lanes[k].index, s.lanes[k].index);
    EXPECT_EQ(r->lanes[k].kind, s.lanes[k].kind);
    EXPECT_EQ(r->lanes[k].width, s.lanes[k].width);
    EXPECT_EQ(r->lanes[k].shape.points(), s.lanes[k].shape.points());
  }
  EXPECT_EQ(r->lane_map().lanes().size(), s.lanes.size());
  // Reading the attributes alone agrees, and a second round trip is the identity.
  auto info = read_shard_info(path);
  ASSERT_TRUE(info);
  EXPECT_EQ(info->frames, 9);
  std::string again = dir + "/again.h5";
  ASSERT_TRUE(write_shard(again, *r));
  auto r2 = read_shard(again);
  ASSERT_TRUE(r2);
  for (size_t k = 0; k < r->frames.size(); ++k) expect_frame_eq(r->frames[k], r2->frames[k], static_cast<int>(k));
  fs::remove_all(dir);
}

TEST(Shard, EmptyShardRoundTrips) {
  std::string dir = temp_dir("empty");
  Shard s = synthetic_shard(1, 0, 0);
  ASSERT_TRUE(write_shard(dir + "/e.h5", s));
  auto r = read_shard(dir + "/e.h5");
  ASSERT_TRUE(r) << r.message();
  EXPECT_EQ(r->frames.size(), 0u);
  fs::remove_all(dir);
}

TEST(Shard, WriterRejectsAWrongImageSizeNamingTheFile) {
  std::string dir = temp_dir("badimg");
  Shard s = synthetic_shard(1, 0, 2);
  s.frames[1].image = random_image(1, 32, 32);
  Status st = write_shard(dir + "/b.h5", s);
  ASSERT_FALSE(st);
  EXPECT_NE(st.message().find(dir + "/b.h5"), std::string::npos) << st.message();
  EXPECT_NE(st.message().find("image"), std::string::npos) << st.message();
  EXPECT_FALSE(fs::exists(dir + "/b.h5"));
  for (const auto& e : fs::directory_iterator(dir)) ADD_FAILURE() << "left behind: " << e.path();
  fs::remove_all(dir);
}

TEST(Shard, CrashBeforeRenameKeepsThePreviousFileAndNoHalfFile) {
  std::string dir = temp_dir("crash");
  std::string path = dir + "/train_r5_s0.h5";
  // No previous file: a crash leaves nothing under the final name.
  pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    WriteHooks h;
    h.before_rename = [](const std::string&) { _exit(3); };  // dies between sync and rename
    write_shard(path, synthetic_shard(5, 0, 4), h);
    _exit(0);
  }
  int status = 0;
  waitpid(pid, &status, 0);
  ASSERT_TRUE(WIFEXITED(status));
  ASSERT_EQ(WEXITSTATUS(status), 3);
  EXPECT_FALSE(fs::exists(path));
  // A previous file survives a crashed rewrite, bit for bit.
  ASSERT_TRUE(write_shard(path, synthetic_shard(5, 0, 3)));
  std::ifstream before_f(path, std::ios::binary);
  std::string before((std::istreambuf_iterator<char>(before_f)), {});
  pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    WriteHooks h;
    h.before_rename = [](const std::string&) { std::abort(); };
    write_shard(path, synthetic_shard(5, 0, 8), h);
    _exit(0);
  }
  waitpid(pid, &status, 0);
  ASSERT_TRUE(WIFSIGNALED(status));
  std::ifstream after_f(path, std::ios::binary);
  std::string after((std::istreambuf_iterator<char>(after_f)), {});
  EXPECT_EQ(before, after);
  auto r = read_shard(path);
  ASSERT_TRUE(r) << r.message();
  EXPECT_EQ(r->frames.size(), 3u);
  // The crashed writer's temporary file is not a shard the builder would pick up.
  int tmp = 0;
  for (const auto& e : fs::directory_iterator(dir)) {
    if (e.path() == path) continue;
    ++tmp;
    EXPECT_NE(e.path().extension(), ".h5") << e.path();
  }
  EXPECT_EQ(tmp, 2);
  // A rerun overwrites atomically.
  ASSERT_TRUE(write_shard(path, synthetic_shard(5, 0, 8)));
  r = read_shard(path);
  ASSERT_TRUE(r);
  EXPECT_EQ(r->frames.size(), 8u);
  fs::remove_all(dir);
}

TEST(Shard, ReaderRejectsWrongFormatVersionAndShapeWithOneLineNamingTheFile) {
  std::string dir = temp_dir("reject");
  Shard s = synthetic_shard(2, 1, 3);
  std::string good = dir + "/good.h5";
  ASSERT_TRUE(write_shard(good, s));
  auto check = [&](const std::string& path, const std::string& needle) {
    auto r = read_shard(path);
    ASSERT_FALSE(r) << path;
    EXPECT_TRUE(one_line(r.message())) << r.message();
    EXPECT_EQ(r.message().rfind(path, 0), 0u) << r.message();
    EXPECT_NE(r.message().find(needle), std::string::npos) << r.message();
  };
  std::string f1 = dir + "/format.h5";
  fs::copy_file(good, f1);
  set_string_attr(f1, "format", "something-else");
  check(f1, "format 'something-else'");
  std::string f2 = dir + "/version.h5";
  fs::copy_file(good, f2);
  set_int_attr(f2, "version", 2);
  check(f2, "version 2 is not supported");
  std::string f3 = dir + "/shape.h5";
  fs::copy_file(good, f3);
  replace_float_dataset(f3, "frames/expert_route", {19, 2}, 3);
  check(f3, "frames/expert_route: shape [3, 19, 2] (expected [3, 20, 2])");
  std::string f4 = dir + "/rows.h5";
  fs::copy_file(good, f4);
  replace_float_dataset(f4, "frames/speed", {}, 2);
  check(f4, "frames/speed: shape [2] (expected [3])");
  std::string f5 = dir + "/text.h5";
  std::ofstream(f5) << "not hdf5\n";
  check(f5, "not an HDF5 file");
  check(dir + "/missing.h5", "cannot open");
  fs::remove_all(dir);
}
