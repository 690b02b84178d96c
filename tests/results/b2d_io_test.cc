// Bench2Drive JSON out and in: the merged.json and checkpoint layouts (key order, no "index" in
// merged records, string-descending route_id order, the x220 header), import validation with
// one-line errors and nothing written on failure, duplicates, and export -> import round trips
// that give the same scores.
#include "results/b2d_io.h"

#include <gtest/gtest.h>

#include <fstream>

#include "leaderboard.h"
#include "records.h"
#include "results/scoring.h"
#include "results/store.h"

using namespace cvla;
using cvla::testing::Rec;
using cvla::testing::record;
using cvla::testing::TempDir;
using cvla::testing::Leaderboard;
using cvla::testing::leaderboard_run;
using cvla::testing::leaderboard_file;
using cvla::testing::jc_json;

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

// Files that import_b2d() must refuse: a one-line error "FILE: ..." containing `want`.
struct Case {
  std::string name;
  nlohmann::ordered_json j;
  std::string want;
};
void expect_refused(Fixture& f, const std::vector<Case>& cases) {
  for (const auto& c : cases) {
    std::string file = f.write(c.name, c.j);
    auto rep = import_b2d(*f.store, file);
    ASSERT_FALSE(rep.is_ok()) << c.name;
    EXPECT_EQ(rep.message().rfind(file + ": ", 0), 0u) << rep.message();
    EXPECT_NE(rep.message().find(c.want), std::string::npos) << rep.message();
    EXPECT_EQ(rep.message().find('\n'), std::string::npos) << rep.message();
  }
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
    EXPECT_EQ(rep->suite_size, 4);  // our export: its progress total, or the routes present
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

TEST(ImportB2d, BareCarlaRecordsScoreOverTheSuiteOf220) {
  Fixture f(varied());
  auto ours = score_stored_run(*f.store, f.run);
  auto j = export_b2d(*f.store, f.run, B2dLayout::Merged, false);
  auto rep = import_b2d(*f.store, f.write("carla.json", *j));
  ASSERT_TRUE(rep.is_ok()) << rep.message();
  EXPECT_EQ(rep->suite_size, 220);
  auto back = score_stored_run(*f.store, rep->run_id);
  // CARLA records: Bench2Drive divides by 220 whatever the file holds; the stored mean beside.
  EXPECT_DOUBLE_EQ(back->score.driving_score, ours->score.driving_score * 4 / 220);
  EXPECT_DOUBLE_EQ(back->score.driving_score, rep->literal.driving_score);
  EXPECT_DOUBLE_EQ(back->score.success_rate, rep->literal.success_rate);
  EXPECT_EQ(back->score.driving_score_stored, ours->score.driving_score);
  EXPECT_EQ(back->score.success_rate_stored, ours->score.success_rate);
  EXPECT_EQ(back->score.routes_missing, 216);
  EXPECT_FALSE(back->score.complete);
  EXPECT_EQ(back->score.efficiency, ours->score.efficiency);
  EXPECT_EQ(back->score.per_km, ours->score.per_km);
  // Scenario types from the names; no comfort and no Traffic_Signs inputs in CARLA records: the
  // failed SignalizedJunctionLeftTurn route without red light or stop needs the map.
  EXPECT_EQ(back->score.scenarios.count("SignalizedJunctionLeftTurn"), 1u);
  EXPECT_EQ(back->score.comfort_routes, 0);
  const AbilityScore& ts = back->score.abilities[static_cast<int>(Ability::TrafficSigns)];
  EXPECT_TRUE(ts.needs_map);
  EXPECT_TRUE(std::isnan(ts.value()));
  EXPECT_EQ(back->score.traffic_signs_unknown, 1);
  EXPECT_FALSE(back->score.abilities_complete);  // the mean is partial
  EXPECT_FALSE(std::isnan(back->score.ability_mean));
}

TEST(ImportB2d, RepeatedRouteIsRefused) {
  Fixture f(varied());
  auto j = *export_b2d(*f.store, f.run, B2dLayout::Merged);
  auto first = j["_checkpoint"]["records"][0];
  j["_checkpoint"]["records"].push_back(first);  // route 5 twice
  j["eval num"] = 5;
  std::string file = f.write("dups.json", j);
  auto rep = import_b2d(*f.store, file);
  ASSERT_FALSE(rep.is_ok());
  EXPECT_EQ(rep.message(), file + ": record 4: route 5 (RouteScenario_5_rep0) appears twice (records 0 and 4)");
  EXPECT_EQ(f.store->campaigns()->size(), 1u);
}

TEST(ImportB2d, ValidationErrorsAreOneLineAndWriteNothing) {
  Fixture f(varied());
  auto base = *export_b2d(*f.store, f.run, B2dLayout::Merged);
  auto ckpt = *export_b2d(*f.store, f.run, B2dLayout::Checkpoint);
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
  expect_refused(f, cases);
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

// ---------------------------------------------------------------------------------------------
// A leaderboard run made here in Bench2Drive's layout (CARLA records: no "criticvla" object):
// 36 of 40 routes present (4 never produced a record), every ability covered, Traffic_Signs
// failures before, at and after their junction.
namespace {

// Bench2Drive's ability lists for the types above (tools/ability_benchmark.py, spec 6.3),
// written out again here so the test does not read ours.
std::vector<std::string> lb_abilities(const std::string& t) {
  if (t == "Accident" || t == "ConstructionObstacleTwoWays") return {"Overtaking"};
  if (t == "HighwayCutIn") return {"Merging"};
  if (t == "ParkingCutIn") return {"Emergency_Brake"};
  if (t == "InvadingTurn" || t == "YieldToEmergencyVehicle") return {"Give_Way"};
  if (t == "SignalizedJunctionLeftTurn") return {"Merging", "Traffic_Signs"};
  if (t == "PedestrianCrossing") return {"Emergency_Brake", "Traffic_Signs"};
  return {"Traffic_Signs"};  // the Vanilla turn, T_Junction
}

struct Expected {
  double ds = 0, sr = 0;
  std::map<std::string, double> ability;
};

// Bench2Drive's rules as its tools apply them (merge: / 220; abilities: present routes only,
// Traffic_Signs credit for a failed route with RC / 100 > jc strictly and no red light or stop).
Expected bench2drive(const Leaderboard& lb, bool with_map) {
  Expected e;
  std::map<std::string, std::pair<int, int>> ab;  // ability -> (numerator, denominator)
  for (const char* a : {"Overtaking", "Merging", "Emergency_Brake", "Give_Way", "Traffic_Signs"}) ab[a] = {0, 0};
  for (const auto& r : lb.records) {
    e.ds += r["scores"]["score_composed"].get<double>();
    bool ok = r["status"] == "Completed" || r["status"] == "Perfect";
    for (const auto& [k, v] : r["infractions"].items())
      if (k != "min_speed_infractions" && !v.empty()) ok = false;
    e.sr += ok;
    std::string name = r["scenario_name"], type = name.substr(0, name.rfind('_'));
    int id = std::stoi(r["route_id"].get<std::string>().substr(14));
    for (const auto& a : lb_abilities(type)) {
      ab[a].second += 1;
      ab[a].first += ok;
      if (a == "Traffic_Signs" && !ok && r["infractions"]["red_light"].empty() &&
          r["infractions"]["stop_infraction"].empty() &&
          r["scores"]["score_route"].get<double>() / 100.0 > lb.jc.at(id))
        ab[a].first += 1;
    }
  }
  e.ds /= 220;
  e.sr /= 220;
  for (const auto& [a, nd] : ab) e.ability[a] = double(nd.first) / nd.second;
  if (!with_map) e.ability.erase("Traffic_Signs");
  return e;
}

nlohmann::ordered_json merged_file(const Leaderboard& lb) {
  Expected e = bench2drive(lb, false);
  nlohmann::ordered_json j;
  for (auto r : lb.records) {
    r.erase("index");
    j["_checkpoint"]["records"].push_back(nlohmann::ordered_json(r));
  }
  j["driving score"] = e.ds;
  j["success rate"] = e.sr;
  j["eval num"] = lb.records.size();
  return j;
}

}  // namespace

TEST(ImportB2d, LeaderboardRunScoresAsBench2Drive) {
  Leaderboard lb = leaderboard_run();
  ASSERT_EQ(lb.records.size(), 36u);
  Fixture f({});
  for (const auto& [name, j] : {std::pair<std::string, nlohmann::ordered_json>{"lb.json", leaderboard_file(lb)},
                                {"merged.json", merged_file(lb)}}) {
    std::string file = f.write(name, j);
    auto rep = import_b2d(*f.store, file);
    ASSERT_TRUE(rep.is_ok()) << rep.message();
    Expected want = bench2drive(lb, false);
    const RunScore& s = rep->score;
    EXPECT_EQ(s.suite_size, 220);
    EXPECT_EQ(s.routes_missing, 184);
    EXPECT_NEAR(s.driving_score, want.ds, 1e-9) << name;
    EXPECT_NEAR(100 * s.success_rate, 100 * want.sr, 1e-9) << name;
    if (name == "merged.json") {  // the file's own figures
      EXPECT_NEAR(s.driving_score, j["driving score"].get<double>(), 1e-6);
      EXPECT_NEAR(100 * s.success_rate, 100 * j["success rate"].get<double>(), 1e-6);
    }
    EXPECT_NEAR(s.driving_score_stored, want.ds * 220 / 36, 1e-9);
    for (Ability a : kAllAbilities) {
      const AbilityScore& x = s.abilities[static_cast<int>(a)];
      if (a == Ability::TrafficSigns) {
        EXPECT_TRUE(x.needs_map);
        EXPECT_TRUE(std::isnan(x.value()));
      } else {
        EXPECT_NEAR(x.value(), want.ability.at(ability_name(a)), 1e-12) << ability_name(a);
      }
    }
    EXPECT_FALSE(s.abilities_complete);
    // Route identity: Bench2Drive's route id, scenario name and town kept as they were.
    auto stored = f.store->results(rep->run_id);
    ASSERT_EQ(stored->size(), 36u);
    EXPECT_EQ((*stored)[0].record["route_id"], "RouteScenario_3000_rep0");
    EXPECT_EQ((*stored)[0].record["scenario_name"], "Accident_3000");
    EXPECT_EQ((*stored)[0].record["town_name"], "Town12");
  }
}

TEST(ImportB2d, JunctionCompletionMakesTrafficSignsExact) {
  Leaderboard lb = leaderboard_run();
  Fixture f({});
  std::string file = f.write("lb.json", leaderboard_file(lb));
  auto parsed = read_b2d_file(file);
  ASSERT_TRUE(parsed.is_ok()) << parsed.message();
  std::string jfile = f.write("jc.json", jc_json(lb.jc));
  auto jc = read_junction_completion(jfile, *parsed);
  ASSERT_TRUE(jc.is_ok()) << jc.message();
  B2dImportOptions opt;
  opt.junction_completion = *jc;
  auto rep = import_b2d(*f.store, *parsed, file, opt);
  ASSERT_TRUE(rep.is_ok()) << rep.message();
  Expected want = bench2drive(lb, true);
  const AbilityScore& ts = rep->score.abilities[static_cast<int>(Ability::TrafficSigns)];
  EXPECT_FALSE(ts.needs_map);
  EXPECT_NEAR(ts.value(), want.ability.at("Traffic_Signs"), 1e-12);
  EXPECT_GT(ts.partial_credits, 0);  // RC 30 past jc 0.25 (credit) but not jc 0.5 or 0.3 (a tie)
  EXPECT_TRUE(rep->score.abilities_complete);
  double mean = 0;
  for (const auto& [a, v] : want.ability) mean += v / 5;
  EXPECT_NEAR(rep->score.ability_mean, mean, 1e-12);
  // The same run read back from the store (the report's path).
  auto back = score_stored_run(*f.store, rep->run_id);
  EXPECT_EQ(back->score.abilities[static_cast<int>(Ability::TrafficSigns)].value(), ts.value());
  // One junction completion just below RC/100 gives the credit, one equal to it does not.
  std::map<int, double> tweak = lb.jc;
  int clean_ts = -1;
  for (const auto& r : lb.records)
    if (r["scores"]["score_route"] == 30 && r["scenario_name"].get<std::string>().rfind("T_Junction", 0) == 0)
      clean_ts = std::stoi(r["route_id"].get<std::string>().substr(14));
  ASSERT_GE(clean_ts, 0);
  auto credits = [&](double v) {
    tweak[clean_ts] = v;
    B2dImportOptions o;
    o.junction_completion = *read_junction_completion(f.write("jc2.json", jc_json(tweak)), *parsed);
    auto r = import_b2d(*f.store, *parsed, file, o);
    EXPECT_TRUE(r.is_ok()) << r.message();
    return r.is_ok() ? r->score.abilities[static_cast<int>(Ability::TrafficSigns)].partial_credits : -1;
  };
  EXPECT_EQ(credits(std::nextafter(0.3, 0.0)), credits(0.3) + 1);  // RC 30: 0.3 > jc strictly
}

TEST(ImportB2d, BadLeaderboardInputIsOneLineAndStoresNothing) {
  Leaderboard lb = leaderboard_run();
  Fixture f({});
  std::vector<Case> cases;
  auto other = leaderboard_file(lb);
  other["_checkpoint"]["progress"] = {36, 44};
  cases.push_back({"size44.json", other, "says a suite of 44 routes, not 220 (records of another suite size"});
  Leaderboard big;
  for (int k = 0; k < 221; ++k) {
    Rec r;
    r.route = k;
    r.criticvla = false;
    big.records.push_back(record(r));
  }
  cases.push_back({"big.json", merged_file(big), "221 routes, more than the suite's 220"});
  auto dup = leaderboard_file(lb);
  dup["_checkpoint"]["records"][5]["route_id"] = dup["_checkpoint"]["records"][2]["route_id"];
  cases.push_back({"dup.json", dup, "record 5: route 3014 (RouteScenario_3014_rep0) appears twice (records 2 and 5)"});
  auto noscores = leaderboard_file(lb);
  noscores["_checkpoint"]["records"][3].erase("scores");
  cases.push_back({"noscores.json", noscores, "record 3: route record RouteScenario_3021_rep0: field 'scores' is missing"});
  expect_refused(f, cases);
  // Junction-completion files: unknown route, out of [0, 1], not a number, a needed route left out.
  std::string file = f.write("lb.json", leaderboard_file(lb));
  auto parsed = read_b2d_file(file);
  ASSERT_TRUE(parsed.is_ok());
  std::vector<std::pair<nlohmann::ordered_json, std::string>> bad;
  auto j1 = jc_json(lb.jc);
  j1["99"] = 0.5;
  bad.push_back({j1, "route 99 is not a route of the imported file"});
  auto j2 = jc_json(lb.jc);
  j2["3000"] = 1.5;
  bad.push_back({j2, "route 3000: junction completion 1.5 is outside [0, 1]"});
  auto j3 = jc_json(lb.jc);
  j3["3000"] = -0.01;
  bad.push_back({j3, "route 3000: junction completion -0.01 is outside [0, 1]"});
  auto j4 = jc_json(lb.jc);
  j4["3000"] = "half";
  bad.push_back({j4, "route 3000: the junction completion must be a number"});
  auto j5 = jc_json(lb.jc);
  j5["RouteScenario_3000_rep0"] = 0.5;
  bad.push_back({j5, "key 'RouteScenario_3000_rep0' is not a route id"});
  bad.push_back({jc_json({}), "no junction completion for"});
  bad.push_back({nlohmann::ordered_json::array(), "not a JSON object"});
  for (size_t i = 0; i < bad.size(); ++i) {
    std::string jf = f.write("jc" + std::to_string(i) + ".json", bad[i].first);
    auto r = read_junction_completion(jf, *parsed);
    ASSERT_FALSE(r.is_ok()) << i;
    EXPECT_EQ(r.message().rfind(jf + ": ", 0), 0u) << r.message();
    EXPECT_NE(r.message().find(bad[i].second), std::string::npos) << r.message();
  }
  // The bounds themselves are accepted.
  auto ok = jc_json(lb.jc);
  ok["3000"] = 0.0;
  ok["3007"] = 1.0;
  EXPECT_TRUE(read_junction_completion(f.write("jcok.json", ok), *parsed).is_ok());
  EXPECT_EQ(f.store->campaigns()->size(), 1u);  // only the fixture's
}
