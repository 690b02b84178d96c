// Bench2Drive JSON out and in: the merged.json and checkpoint layouts (key order, no "index" in
// merged records, string-descending route_id order, the x220 header), import validation with
// one-line errors and nothing written on failure, duplicates, and export -> import round trips
// that give the same scores.
#include "results/b2d_io.h"

#include <gtest/gtest.h>

#include <fstream>

#include "records.h"
#include "results/scoring.h"
#include "results/store.h"

using namespace cvla;
using cvla::testing::Rec;
using cvla::testing::record;
using cvla::testing::TempDir;

namespace {

std::vector<Rec> varied() {
  std::vector<Rec> v;
  Rec a;  // Completed, success
  a.route = 2;
  a.type = "Accident";
  a.min_speed = {95.5, 1000.01, 80};
  a.comfort = 0.75;
  v.push_back(a);
  Rec b;  // Failed past its junction with a collision: Traffic_Signs credit
  b.route = 10;
  b.type = "SignalizedJunctionLeftTurn";
  b.rc = 61.5;
  b.events = {{"collisions_vehicle", 1}};
  b.comfort = 0.5;
  v.push_back(b);
  Rec c;  // Completed with a red light and off-lane driving
  c.route = 1;
  c.type = "OppositeVehicleRunningRedLight";
  c.events = {{"red_light", 1}};
  c.outside_pct = 7.25;
  c.outside_m = 36.25;
  c.comfort = 0.0;
  v.push_back(c);
  Rec d;  // Blocked, no min-speed entries
  d.route = 5;
  d.type = "YieldToEmergencyVehicle";
  d.rc = 12.34;
  d.fail = "Agent got blocked";
  d.events = {{"vehicle_blocked", 1}, {"yield_emergency_vehicle_infractions", 1}};
  d.min_speed = {};
  v.push_back(d);
  return v;
}

struct Fixture {
  TempDir dir;
  std::string db = dir.file("r.db");
  std::unique_ptr<Store> store;
  int64_t campaign = 0, run = 0;
  explicit Fixture(const std::vector<Rec>& recs, std::vector<int> extra_planned = {}) {
    store = std::move(Store::open(db, Store::Mode::ReadWrite)).value();
    CampaignInfo c;
    c.name = "ours";
    campaign = *store->create_campaign(c);
    RunInfo r;
    r.campaign_id = campaign;
    r.variant = "full";
    r.seed = 1;
    r.suite = "unit";
    for (const auto& x : recs) r.routes.push_back(x.route);
    for (int e : extra_planned) r.routes.push_back(e);
    run = *store->add_run(r);
    for (const auto& x : recs) {
      auto ok = store->put_result(run, x.route, record(x), x.attempt);
      EXPECT_TRUE(ok.is_ok() && *ok) << ok.message();
    }
  }
  std::string write(const std::string& name, const nlohmann::ordered_json& j) {
    std::string p = dir.file(name);
    std::ofstream(p) << j.dump(4);
    return p;
  }
};

void expect_same_figures(const RunScore& a, const RunScore& b) {
  auto fa = run_figures(a), fb = run_figures(b);
  ASSERT_EQ(fa.size(), fb.size());
  for (size_t i = 0; i < fa.size(); ++i) {
    EXPECT_EQ(fa[i].first, fb[i].first);
    if (std::isnan(fa[i].second))
      EXPECT_TRUE(std::isnan(fb[i].second)) << fa[i].first;
    else
      EXPECT_EQ(fa[i].second, fb[i].second) << fa[i].first;
  }
  EXPECT_EQ(a.planned, b.planned);
  EXPECT_EQ(a.complete, b.complete);
}

}  // namespace

TEST(ExportB2d, MergedLayout) {
  Fixture f(varied());
  auto j = export_b2d(*f.store, f.run, B2dLayout::Merged);
  ASSERT_TRUE(j.is_ok()) << j.message();
  std::vector<std::string> top;
  for (auto it = j->begin(); it != j->end(); ++it) top.push_back(it.key());
  EXPECT_EQ(top, std::vector<std::string>({"_checkpoint", "driving score", "success rate", "eval num"}));
  const auto& recs = (*j)["_checkpoint"]["records"];
  ASSERT_EQ(recs.size(), 4u);
  // route_id sorted as strings, descending: "5_" > "2_" > "1_" > "10" ('_' sorts after '0').
  std::vector<std::string> ids;
  for (const auto& r : recs) ids.push_back(r["route_id"]);
  EXPECT_EQ(ids, std::vector<std::string>({"RouteScenario_5_rep0", "RouteScenario_2_rep0",
                                           "RouteScenario_1_rep0", "RouteScenario_10_rep0"}));
  std::vector<std::string> keys;
  for (auto it = recs[0].begin(); it != recs[0].end(); ++it) keys.push_back(it.key());
  EXPECT_EQ(keys, std::vector<std::string>({"route_id", "scenario_name", "weather_id", "save_name", "status",
                                            "num_infractions", "infractions", "scores", "meta", "town_name",
                                            "criticvla"}));
  std::vector<std::string> ikeys;
  for (auto it = recs[0]["infractions"].begin(); it != recs[0]["infractions"].end(); ++it)
    ikeys.push_back(it.key());
  EXPECT_EQ(ikeys, std::vector<std::string>(kB2dInfractionKeys.begin(), kB2dInfractionKeys.end()));
  EXPECT_EQ(recs[0]["status"], "Failed - Agent got blocked");
  EXPECT_EQ(recs[1]["scores"]["score_route"], 100);  // an integer, as Bench2Drive writes it
  EXPECT_TRUE(recs[1]["scores"]["score_route"].is_number_integer());
  double sum = 0;
  for (const auto& r : recs) sum += r["scores"]["score_composed"].get<double>();
  EXPECT_DOUBLE_EQ((*j)["driving score"].get<double>(), sum / 220);
  EXPECT_DOUBLE_EQ((*j)["success rate"].get<double>(), 1 / 220.0);
  EXPECT_EQ((*j)["eval num"], 4);
  // Without extras: Bench2Drive's keys only.
  auto bare = export_b2d(*f.store, f.run, B2dLayout::Merged, false);
  EXPECT_FALSE((*bare)["_checkpoint"]["records"][0].contains("criticvla"));
  EXPECT_FALSE((*bare)["_checkpoint"]["records"][0].contains("index"));
}

TEST(ExportB2d, CheckpointLayoutWithGlobalRecordWhenComplete) {
  Fixture part(varied(), {99});  // one planned route without a result
  auto p = export_b2d(*part.store, part.run, B2dLayout::Checkpoint);
  ASSERT_TRUE(p.is_ok()) << p.message();
  EXPECT_EQ((*p)["_checkpoint"]["progress"], nlohmann::ordered_json({4, 5}));
  EXPECT_TRUE((*p)["_checkpoint"]["global_record"].empty());
  EXPECT_EQ((*p)["entry_status"], "Started");
  EXPECT_EQ((*p)["eligible"], false);

  Fixture f(varied());
  auto j = export_b2d(*f.store, f.run, B2dLayout::Checkpoint);
  ASSERT_TRUE(j.is_ok()) << j.message();
  std::vector<std::string> top;
  for (auto it = j->begin(); it != j->end(); ++it) top.push_back(it.key());
  EXPECT_EQ(top, std::vector<std::string>(
                     {"_checkpoint", "entry_status", "eligible", "sensors", "values", "labels"}));
  const auto& recs = (*j)["_checkpoint"]["records"];
  ASSERT_EQ(recs.size(), 4u);
  EXPECT_EQ(recs[0]["index"], 1);  // by route, with "index" first
  EXPECT_EQ(recs[0].begin().key(), "index");
  EXPECT_EQ((*j)["entry_status"], "Finished");
  const auto& g = (*j)["_checkpoint"]["global_record"];
  EXPECT_EQ(g["status"], "Failed");
  EXPECT_EQ(g["route_id"], -1);
  double ds = 0;
  for (const auto& r : recs) ds += r["scores"]["score_composed"].get<double>();
  EXPECT_DOUBLE_EQ(g["scores_mean"]["score_composed"].get<double>(), py_round(ds / 4, 3));
  // km = (1 + 0.615 + 1 + 0.1234) = 2.7384; 1 vehicle collision per 2.7384 km.
  EXPECT_DOUBLE_EQ(g["infractions"]["collisions_vehicle"].get<double>(), py_round(1 / 2.7384, 3));
  EXPECT_DOUBLE_EQ(g["infractions"]["outside_route_lanes"].get<double>(), py_round(0.03625, 3));
  EXPECT_EQ(g["meta"]["exceptions"].size(), 2u);
  EXPECT_EQ((*j)["values"].size(), 15u);
  EXPECT_EQ((*j)["labels"].size(), 15u);
  EXPECT_EQ((*j)["labels"][0], "Avg. driving score");
  EXPECT_EQ((*j)["values"][0], py_repr(py_round(ds / 4, 3)));
}

TEST(ExportB2d, UnknownRun) {
  Fixture f(varied());
  auto j = export_b2d(*f.store, 42, B2dLayout::Merged);
  ASSERT_FALSE(j.is_ok());
  EXPECT_NE(j.message().find("run 42 does not exist"), std::string::npos);
}

TEST(ImportB2d, RoundTripGivesTheSameScores) {
  Fixture f(varied());
  auto ours = score_stored_run(*f.store, f.run);
  ASSERT_TRUE(ours.is_ok());
  EXPECT_EQ(ours->score.abilities[static_cast<int>(Ability::TrafficSigns)].partial_credits, 1);
  for (auto layout : {B2dLayout::Merged, B2dLayout::Checkpoint}) {
    auto j = export_b2d(*f.store, f.run, layout);
    ASSERT_TRUE(j.is_ok());
    std::string file = f.write(layout == B2dLayout::Merged ? "merged.json" : "ckpt.json", *j);
    auto rep = import_b2d(*f.store, file);
    ASSERT_TRUE(rep.is_ok()) << rep.message();
    EXPECT_EQ(rep->records, 4);
    EXPECT_EQ(rep->stored, 4);
    EXPECT_EQ(rep->duplicates, 0);
    EXPECT_TRUE(rep->campaign_created);
    auto run = f.store->run(rep->run_id);
    EXPECT_EQ(run->source, "import:" + file);
    EXPECT_EQ(run->routes, std::vector<int>({1, 2, 5, 10}));
    EXPECT_EQ(f.store->campaign(rep->campaign_id)->name,
              layout == B2dLayout::Merged ? "merged.json" : "ckpt.json");
    auto back = score_stored_run(*f.store, rep->run_id);
    ASSERT_TRUE(back.is_ok());
    expect_same_figures(ours->score, back->score);
    // The same records again: exporting the imported run gives the same file.
    auto again = export_b2d(*f.store, rep->run_id, layout);
    if (layout == B2dLayout::Merged)
      EXPECT_EQ(again->dump(), j->dump());
    else
      EXPECT_EQ((*again)["_checkpoint"].dump(), (*j)["_checkpoint"].dump());
    if (layout == B2dLayout::Merged) {
      EXPECT_DOUBLE_EQ(rep->literal.driving_score, *rep->declared_driving_score);
      EXPECT_DOUBLE_EQ(rep->literal.success_rate, *rep->declared_success_rate);
    } else {
      EXPECT_EQ(*rep->declared_total, 4);
    }
  }
  // Importing the same file name again adds a run to the existing campaign.
  auto j = export_b2d(*f.store, f.run, B2dLayout::Merged);
  auto rep = import_b2d(*f.store, f.write("merged.json", *j));
  ASSERT_TRUE(rep.is_ok());
  EXPECT_FALSE(rep->campaign_created);
  EXPECT_EQ(f.store->runs(rep->campaign_id)->size(), 2u);
}

TEST(ImportB2d, BareCarlaRecordsScoreTheSameExceptOurExtras) {
  Fixture f(varied());
  auto ours = score_stored_run(*f.store, f.run);
  auto j = export_b2d(*f.store, f.run, B2dLayout::Merged, false);
  auto rep = import_b2d(*f.store, f.write("carla.json", *j));
  ASSERT_TRUE(rep.is_ok()) << rep.message();
  auto back = score_stored_run(*f.store, rep->run_id);
  EXPECT_EQ(back->score.driving_score, ours->score.driving_score);
  EXPECT_EQ(back->score.success_rate, ours->score.success_rate);
  EXPECT_EQ(back->score.efficiency, ours->score.efficiency);
  EXPECT_EQ(back->score.per_km, ours->score.per_km);
  // Scenario types from the names; no comfort and no Traffic_Signs inputs in CARLA records.
  EXPECT_EQ(back->score.scenarios.count("SignalizedJunctionLeftTurn"), 1u);
  EXPECT_EQ(back->score.comfort_routes, 0);
  EXPECT_EQ(back->score.abilities[static_cast<int>(Ability::TrafficSigns)].partial_credits, 0);
  EXPECT_EQ(back->score.traffic_signs_unknown, 1);
}

TEST(ImportB2d, DuplicatesAreCountedAndNotStored) {
  Fixture f(varied());
  auto j = *export_b2d(*f.store, f.run, B2dLayout::Merged);
  auto first = j["_checkpoint"]["records"][0];
  j["_checkpoint"]["records"].push_back(first);  // route 5 twice, as merge keeps duplicates
  j["eval num"] = 5;
  auto rep = import_b2d(*f.store, f.write("dups.json", j));
  ASSERT_TRUE(rep.is_ok()) << rep.message();
  EXPECT_EQ(rep->records, 5);
  EXPECT_EQ(rep->stored, 4);
  EXPECT_EQ(rep->duplicates, 1);
  EXPECT_EQ(rep->literal.eval_num, 5);  // Bench2Drive's own figure counts it twice
  double sum = 0;
  for (const auto& r : j["_checkpoint"]["records"]) sum += r["scores"]["score_composed"].get<double>();
  EXPECT_DOUBLE_EQ(rep->literal.driving_score, sum / 220);
  auto back = score_stored_run(*f.store, rep->run_id);
  EXPECT_EQ(back->score.present, 4);
  EXPECT_EQ(back->score.driving_score, score_stored_run(*f.store, f.run)->score.driving_score);
}

TEST(ImportB2d, ValidationErrorsAreOneLineAndWriteNothing) {
  Fixture f(varied());
  auto base = *export_b2d(*f.store, f.run, B2dLayout::Merged);
  auto ckpt = *export_b2d(*f.store, f.run, B2dLayout::Checkpoint);
  struct Case {
    std::string name;
    nlohmann::ordered_json j;
    std::string want;
  };
  std::vector<Case> cases;
  auto c1 = base;
  c1["_checkpoint"]["records"][1].erase("scores");
  cases.push_back(
      {"noscores.json", c1, "record 1: route record RouteScenario_2_rep0: field 'scores' is missing"});
  auto c2 = base;
  c2["_checkpoint"]["records"][0]["status"] = "Failed - Agent exploded";
  cases.push_back({"status.json", c2, "not a Bench2Drive status"});
  auto c3 = base;
  c3.erase("eval num");
  cases.push_back({"noeval.json", c3, "field 'eval num' is missing"});
  auto c4 = base;
  c4["driving score"] = "high";
  cases.push_back({"ds.json", c4, "field 'driving score' must be a number"});
  auto c5 = ckpt;
  c5["_checkpoint"]["records"][2].erase("index");
  cases.push_back({"noindex.json", c5, "record 2: field 'index' is missing"});
  auto c6 = ckpt;
  c6["entry_status"] = "Done";
  cases.push_back({"entry.json", c6, "not a Bench2Drive entry status"});
  auto c7 = ckpt;
  c7["_checkpoint"]["progress"] = {1};
  cases.push_back({"progress.json", c7, "_checkpoint.progress"});
  cases.push_back({"plain.json", nlohmann::ordered_json({{"records", 1}}), "field '_checkpoint' is missing"});
  auto c8 = base;
  c8["_checkpoint"].erase("records");
  cases.push_back({"norecords.json", c8, "field '_checkpoint.records' is missing"});
  auto c9 = base;
  c9["_checkpoint"]["records"][0]["infractions"]["red_light"] = {1};
  cases.push_back({"redlight.json", c9, "infractions.red_light' must hold strings only"});
  for (const auto& c : cases) {
    std::string file = f.write(c.name, c.j);
    auto rep = import_b2d(*f.store, file);
    ASSERT_FALSE(rep.is_ok()) << c.name;
    EXPECT_EQ(rep.message().rfind(file + ": ", 0), 0u) << rep.message();
    EXPECT_NE(rep.message().find(c.want), std::string::npos) << rep.message();
    EXPECT_EQ(rep.message().find('\n'), std::string::npos) << rep.message();
  }
  std::string notjson = f.dir.file("bad.json");
  std::ofstream(notjson) << "{\"_checkpoint\": [1, 2,";
  auto r1 = import_b2d(*f.store, notjson);
  EXPECT_NE(r1.message().find("not JSON"), std::string::npos);
  EXPECT_EQ(r1.message().find('\n'), std::string::npos);
  auto r2 = import_b2d(*f.store, f.dir.file("absent.json"));
  EXPECT_NE(r2.message().find("cannot read the file"), std::string::npos);
  // Nothing was written by any failed import.
  EXPECT_EQ(f.store->campaigns()->size(), 1u);
}
