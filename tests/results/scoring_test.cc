// Run-level rules: DS and SR over the planned routes with the incomplete flag versus
// Bench2Drive's literal x220 division (duplicates kept), the Traffic_Signs partial credit on both
// sides of jc, ability denominators that skip missing routes, Efficiency and Comfortness means,
// per-scenario success, infraction rates per km, and mean / sample std / n over 1, 2, 3 seeds.
#include "results/scoring.h"

#include <gtest/gtest.h>

#include <cmath>

#include "records.h"
#include "results/abilities.h"

using namespace cvla;
using cvla::testing::Rec;
using cvla::testing::record;

namespace {
RouteFigures figs(const Rec& r) {
  auto f = route_figures(record(r));
  EXPECT_TRUE(f.is_ok()) << f.message();
  return f.is_ok() ? *f : RouteFigures();
}
Rec failed(int route, double rc, const std::string& type = "Accident") {
  Rec r;
  r.route = route;
  r.rc = rc;
  r.type = type;
  return r;
}
Rec done(int route, const std::string& type = "Accident") {
  Rec r;
  r.route = route;
  r.type = type;
  return r;
}
}  // namespace

TEST(DrivingScore, DividesByPlannedRoutesAndFlagsMissingOnes) {
  std::vector<RouteFigures> rs = {figs(done(0)), figs(failed(1, 50)), figs(failed(2, 20))};
  RunScore s = score_run(rs, {0, 1, 2, 3});
  EXPECT_EQ(s.planned, 4);
  EXPECT_EQ(s.present, 3);
  EXPECT_FALSE(s.complete);
  EXPECT_EQ(s.missing, std::vector<int>({3}));
  EXPECT_DOUBLE_EQ(s.driving_score, (100 + 50 + 20) / 4.0);
  EXPECT_EQ(s.successes, 1);
  EXPECT_DOUBLE_EQ(s.success_rate, 0.25);
  // The same results against the three planned routes: complete.
  RunScore c = score_run(rs, {0, 1, 2});
  EXPECT_TRUE(c.complete);
  EXPECT_TRUE(c.missing.empty());
  EXPECT_DOUBLE_EQ(c.driving_score, 170 / 3.0);
  EXPECT_DOUBLE_EQ(c.success_rate, 1 / 3.0);
}

TEST(DrivingScore, LiteralBench2DriveDividesBy220AndKeepsDuplicates) {
  std::vector<RouteFigures> rs = {figs(done(0)), figs(failed(1, 50)), figs(failed(1, 50)),
                                  figs(failed(2, 20))};
  B2dLiteral l = b2d_literal(rs);
  EXPECT_EQ(l.eval_num, 4);
  EXPECT_DOUBLE_EQ(l.driving_score, (100 + 50 + 50 + 20) / 220.0);
  EXPECT_DOUBLE_EQ(l.success_rate, 1 / 220.0);
  // Ours keeps the first result of a route and says so.
  RunScore s = score_run(rs, {0, 1, 2});
  EXPECT_EQ(s.duplicates, 1);
  EXPECT_DOUBLE_EQ(s.driving_score, 170 / 3.0);
  // A result for a route the run did not plan is ignored and counted.
  RunScore u = score_run({figs(done(0)), figs(done(9))}, {0});
  EXPECT_EQ(u.unplanned, 1);
  EXPECT_DOUBLE_EQ(u.driving_score, 100);
  // 220 present routes: both agree.
  std::vector<RouteFigures> all;
  std::vector<int> plan;
  for (int i = 0; i < 220; ++i) {
    all.push_back(figs(i % 2 ? done(i) : failed(i, 40)));
    plan.push_back(i);
  }
  EXPECT_NEAR(score_run(all, plan).driving_score, b2d_literal(all).driving_score, 1e-12);
  EXPECT_NEAR(score_run(all, plan).success_rate, b2d_literal(all).success_rate, 1e-12);
}

TEST(TrafficSigns, PartialCreditStrictlyAboveTheFirstJunction) {
  // N = 200, c = 42: jc = (42 + 8) / 200 = 0.25.
  Rec at = failed(0, 25.0, "SignalizedJunctionLeftTurn");
  Rec above = failed(1, 25.01, "SignalizedJunctionLeftTurn");
  EXPECT_FALSE(traffic_signs_credit(figs(at)));
  EXPECT_TRUE(traffic_signs_credit(figs(above)));
  // Collisions do not matter; a red light or a stop infraction does.
  Rec crash = failed(2, 80, "SignalizedJunctionLeftTurn");
  crash.events = {{"collisions_vehicle", 2}};
  EXPECT_TRUE(traffic_signs_credit(figs(crash)));
  Rec red = failed(3, 80, "SignalizedJunctionLeftTurn");
  red.events = {{"red_light", 1}};
  EXPECT_FALSE(traffic_signs_credit(figs(red)));
  Rec stop = failed(4, 80, "SignalizedJunctionLeftTurn");
  stop.events = {{"stop_infraction", 1}};
  EXPECT_FALSE(traffic_signs_credit(figs(stop)));
  Rec nojunction = failed(5, 80, "SignalizedJunctionLeftTurn");
  nojunction.first_junction = -1;
  EXPECT_FALSE(traffic_signs_credit(figs(nojunction)));

  // In a run: SignalizedJunctionLeftTurn counts for Merging and Traffic_Signs; the credit goes
  // to Traffic_Signs only, and the denominator counts each route once.
  Rec ok = done(6, "SignalizedJunctionLeftTurn");
  RunScore s =
      score_run({figs(at), figs(above), figs(crash), figs(red), figs(stop), figs(nojunction), figs(ok)}, {});
  const AbilityScore& ts = s.abilities[static_cast<int>(Ability::TrafficSigns)];
  const AbilityScore& mg = s.abilities[static_cast<int>(Ability::Merging)];
  EXPECT_EQ(ts.routes, 7);
  EXPECT_EQ(ts.successes, 1);
  EXPECT_EQ(ts.partial_credits, 2);  // above, crash
  EXPECT_DOUBLE_EQ(ts.value(), 3 / 7.0);
  EXPECT_EQ(mg.routes, 7);
  EXPECT_EQ(mg.partial_credits, 0);
  EXPECT_DOUBLE_EQ(mg.value(), 1 / 7.0);
  EXPECT_EQ(s.traffic_signs_unknown, 0);  // nojunction: our route has none, so no credit
  EXPECT_FALSE(ts.needs_map);
  // A record without our route's N (an imported CARLA record) cannot be decided: the value is
  // withheld, never computed without the rule; a given junction completion decides it.
  Rec carla = failed(7, 80, "SignalizedJunctionLeftTurn");
  carla.criticvla = false;
  RunScore u = score_run({figs(ok), figs(carla)}, {});
  EXPECT_TRUE(u.abilities[static_cast<int>(Ability::TrafficSigns)].needs_map);
  EXPECT_TRUE(std::isnan(u.abilities[static_cast<int>(Ability::TrafficSigns)].value()));
  EXPECT_FALSE(u.abilities_complete);
  RouteFigures given = figs(carla);
  given.junction_completion = 0.8;  // RC 80 / 100 is not above it
  EXPECT_FALSE(traffic_signs_credit(given));
  given.junction_completion = 0.79;
  EXPECT_TRUE(traffic_signs_credit(given));
  RunScore g = score_run({figs(ok), given}, {});
  EXPECT_FALSE(g.abilities[static_cast<int>(Ability::TrafficSigns)].needs_map);
  EXPECT_DOUBLE_EQ(g.abilities[static_cast<int>(Ability::TrafficSigns)].value(), 1.0);
  // A successful Traffic_Signs route is counted once, not credited again.
  RunScore one = score_run({figs(ok)}, {});
  EXPECT_DOUBLE_EQ(one.abilities[static_cast<int>(Ability::TrafficSigns)].value(), 1.0);
}

TEST(Abilities, DenominatorsSkipMissingRoutes) {
  // Planned 0..3; route 3 (whatever its type) has no result and counts nowhere.
  RunScore s = score_run(
      {figs(done(0, "Accident")), figs(failed(1, 30, "ParkingCutIn")), figs(done(2, "BlockedIntersection"))},
      {0, 1, 2, 3});
  auto ab = [&](Ability a) { return s.abilities[static_cast<int>(a)]; };
  EXPECT_EQ(ab(Ability::Overtaking).routes, 1);
  EXPECT_DOUBLE_EQ(ab(Ability::Overtaking).value(), 1.0);
  EXPECT_EQ(ab(Ability::EmergencyBrake).routes, 2);  // ParkingCutIn, BlockedIntersection
  EXPECT_DOUBLE_EQ(ab(Ability::EmergencyBrake).value(), 0.5);
  EXPECT_EQ(ab(Ability::TrafficSigns).routes, 1);  // BlockedIntersection
  EXPECT_EQ(ab(Ability::Merging).routes, 0);
  EXPECT_TRUE(std::isnan(ab(Ability::Merging).value()));
  EXPECT_EQ(ab(Ability::GiveWay).routes, 0);
  // The mean is over the abilities that have routes; the run says not all five had.
  EXPECT_DOUBLE_EQ(s.ability_mean, (1.0 + 0.5 + 1.0) / 3);
  EXPECT_FALSE(s.abilities_complete);
  // A type outside the 44 counts for no ability.
  RunScore smoke = score_run({figs(done(0, "Smoke"))}, {});
  for (const auto& a : smoke.abilities) EXPECT_EQ(a.routes, 0);
  EXPECT_TRUE(std::isnan(smoke.ability_mean));
}

TEST(Abilities, TheMapHas44TypesAndBench2Drive220Denominators) {
  EXPECT_EQ(b2d_scenario_types().size(), 44u);
  // bench2drive220.xml: 5 routes per type -> 45/80/60/10/95.
  const int want[] = {45, 80, 60, 10, 95};
  for (Ability a : kAllAbilities)
    EXPECT_EQ(ability_types(a).size() * 5, static_cast<size_t>(want[static_cast<int>(a)])) << ability_name(a);
  EXPECT_EQ(abilities_of("BlockedIntersection"),
            std::vector<Ability>({Ability::EmergencyBrake, Ability::TrafficSigns}));
  EXPECT_EQ(abilities_of("EnterActorFlow"), std::vector<Ability>({Ability::Merging, Ability::TrafficSigns}));
  EXPECT_EQ(abilities_of("YieldToEmergencyVehicle"), std::vector<Ability>({Ability::GiveWay}));
  EXPECT_TRUE(abilities_of("Smoke").empty());
  EXPECT_STREQ(ability_name(Ability::EmergencyBrake), "Emergency_Brake");
}

TEST(Efficiency, MeanOfPerRouteMeansSkippingRoutesWithoutValues) {
  Rec a = done(0);
  a.min_speed = {1000.01, 50};  // -> 50
  Rec b = done(1);
  b.min_speed = {1000, 50};  // -> 525
  Rec c = done(2);
  c.min_speed = {};  // no entries: skipped, not 0
  Rec d = failed(3, 10);
  d.min_speed = {2000};  // all dropped: skipped
  RunScore s = score_run({figs(a), figs(b), figs(c), figs(d)}, {});
  EXPECT_EQ(s.efficiency_routes, 2);
  EXPECT_DOUBLE_EQ(s.efficiency, (50 + 525) / 2.0);
  // Not weighted by the number of checkpoints.
  Rec e = done(4);
  e.min_speed = {10, 10, 10, 10};
  Rec f = done(5);
  f.min_speed = {100};
  EXPECT_DOUBLE_EQ(score_run({figs(e), figs(f)}, {}).efficiency, 55);
}

TEST(Comfort, MeanOfRouteScoresSkippingRoutesWithout) {
  Rec a = done(0);
  a.comfort = 1.0;
  Rec b = done(1);
  b.comfort = 0.25;
  Rec c = done(2);
  c.comfort = -1;  // none
  Rec d = done(3);
  d.criticvla = false;  // imported: none
  RunScore s = score_run({figs(a), figs(b), figs(c), figs(d)}, {});
  EXPECT_EQ(s.comfort_routes, 2);
  EXPECT_DOUBLE_EQ(s.comfort, 0.625);
  Rec zero = done(4);
  zero.comfort = 0.0;  // a real 0 counts
  EXPECT_EQ(score_run({figs(zero)}, {}).comfort_routes, 1);
  EXPECT_DOUBLE_EQ(score_run({figs(zero)}, {}).comfort, 0.0);
}

TEST(Scenarios, SuccessPerType) {
  RunScore s = score_run(
      {figs(done(0, "Accident")), figs(failed(1, 20, "Accident")), figs(done(2, "ParkingCutIn"))}, {});
  EXPECT_EQ(s.scenarios.at("Accident").routes, 2);
  EXPECT_DOUBLE_EQ(s.scenarios.at("Accident").success_rate(), 0.5);
  EXPECT_DOUBLE_EQ(s.scenarios.at("Accident").driving_score(), 60);
  EXPECT_DOUBLE_EQ(s.scenarios.at("ParkingCutIn").success_rate(), 1.0);
}

TEST(Infractions, RatesPerKmDriven) {
  Rec a = failed(0, 50);  // 1 km route, half driven: 0.5 km
  a.events = {{"collisions_vehicle", 2}};
  a.outside_pct = 10;
  a.outside_m = 150;
  Rec b = done(1);  // 1 km
  b.events = {{"collisions_vehicle", 1}, {"red_light", 1}};
  RunScore s = score_run({figs(a), figs(b)}, {});
  EXPECT_DOUBLE_EQ(s.km_driven, 1.5);
  EXPECT_DOUBLE_EQ(s.per_km[kCollisionsVehicle], 2.0);
  EXPECT_DOUBLE_EQ(s.per_km[kRedLight], 1 / 1.5);
  EXPECT_DOUBLE_EQ(s.per_km[kOutsideRouteLanes], 0.15);  // km outside lanes, not divided
  EXPECT_EQ(s.counts[kCollisionsVehicle], 3);
  // Nothing driven: the floor of 0.001 km.
  Rec z = failed(2, 0);
  z.events = {{"collisions_layout", 1}};
  z.min_speed = {};
  RunScore zs = score_run({figs(z)}, {});
  EXPECT_DOUBLE_EQ(zs.km_driven, 0.001);
  EXPECT_DOUBLE_EQ(zs.per_km[kCollisionsLayout], 1000.0);
}

TEST(Seeds, MeanSampleStdAndN) {
  SeedStat one = seed_stat({42.0});
  EXPECT_EQ(one.n, 1);
  EXPECT_DOUBLE_EQ(one.mean, 42.0);
  EXPECT_EQ(one.std, 0.0);
  SeedStat two = seed_stat({1.0, 3.0});
  EXPECT_EQ(two.n, 2);
  EXPECT_DOUBLE_EQ(two.mean, 2.0);
  EXPECT_DOUBLE_EQ(two.std, std::sqrt(2.0));  // n - 1 = 1
  SeedStat three = seed_stat({1.0, 2.0, 4.0});
  EXPECT_EQ(three.n, 3);
  EXPECT_DOUBLE_EQ(three.mean, 7.0 / 3);
  EXPECT_NEAR(three.std, std::sqrt(42.0 / 18.0), 1e-15);  // sum of squares 42/9, over n-1 = 2
  SeedStat none = seed_stat({kNaN, kNaN});
  EXPECT_EQ(none.n, 0);
  EXPECT_TRUE(std::isnan(none.mean));
  EXPECT_EQ(seed_stat({kNaN, 5.0}).n, 1);  // a run without the figure is skipped
}

TEST(Seeds, SummaryPerVariantOverItsRuns) {
  auto run = [](int64_t id, const std::string& v, uint64_t seed, double rc, std::vector<int> plan) {
    RunEntry e;
    e.run_id = id;
    e.variant = v;
    e.seed = seed;
    e.score = score_run({figs(failed(0, rc)), figs(done(1))}, plan);
    return e;
  };
  std::vector<RunEntry> runs = {run(1, "base", 0, 20, {0, 1}), run(2, "full", 0, 60, {0, 1}),
                                run(3, "base", 1, 40, {0, 1}), run(4, "base", 2, 60, {0, 1, 2})};
  auto vs = summarize_variants(runs);
  ASSERT_EQ(vs.size(), 2u);
  EXPECT_EQ(vs[0].variant, "base");
  EXPECT_EQ(vs[0].runs, std::vector<int64_t>({1, 3, 4}));
  EXPECT_EQ(vs[0].incomplete_runs, 1);
  SeedStat ds = vs[0].figure("driving_score");
  EXPECT_EQ(ds.n, 3);
  double a = 60, b = 70, c = 160 / 3.0;
  EXPECT_DOUBLE_EQ(ds.mean, (a + b + c) / 3);
  EXPECT_DOUBLE_EQ(ds.std, seed_stat({a, b, c}).std);
  EXPECT_EQ(vs[1].figure("driving_score").n, 1);
  EXPECT_EQ(vs[1].figure("driving_score").std, 0.0);
  EXPECT_DOUBLE_EQ(vs[1].figure("success_rate").mean, 0.5);
  EXPECT_EQ(vs[0].figure("no.such.figure").n, 0);
  // The JSON has every figure with mean, std, n.
  auto j = variant_summary_json(vs[0]);
  EXPECT_EQ(j["figures"]["driving_score"]["n"], 3);
  EXPECT_TRUE(j["figures"]["ability.Give_Way"]["mean"].is_null());
}

TEST(RunScore, SuiteDivisorCountsMissingRoutesAsZero) {
  // Two stored records of a suite of 220: DS and SR over 220, the stored mean beside.
  std::vector<RouteFigures> rs = {figs(done(0)), figs(failed(1, 50))};
  RunScore s = score_run(rs, {0, 1}, 220);
  EXPECT_EQ(s.suite_size, 220);
  EXPECT_EQ(s.routes_missing, 218);
  EXPECT_FALSE(s.complete);
  EXPECT_DOUBLE_EQ(s.driving_score, 150.0 / 220);
  EXPECT_DOUBLE_EQ(s.success_rate, 1.0 / 220);
  EXPECT_DOUBLE_EQ(s.driving_score_stored, 75.0);
  EXPECT_DOUBLE_EQ(s.success_rate_stored, 0.5);
  // A suite size at or below the planned count changes nothing: the planned routes divide.
  for (int size : {0, 2, 1}) {
    RunScore p = score_run(rs, {0, 1, 2}, size);
    EXPECT_EQ(p.suite_size, 3) << size;
    EXPECT_EQ(p.routes_missing, 1);
    EXPECT_DOUBLE_EQ(p.driving_score, 50.0);
    EXPECT_DOUBLE_EQ(p.driving_score_stored, 75.0);
  }
  RunScore none = score_run({}, {0}, 0);
  EXPECT_TRUE(std::isnan(none.driving_score_stored));
}
