#include "results/figures.h"

#include <cmath>
#include <cstdlib>
#include <sstream>
#include <vector>

#include "core/comfort.h"
#include "core/pyround.h"

namespace cvla {


int b2d_infraction_index(const std::string& key) {
  for (int i = 0; i < kB2dInfractionKinds; ++i)
    if (key == kB2dInfractionKeys[i]) return i;
  return -1;
}

bool is_b2d_status(const std::string& s) {
  static const char* kStatuses[] = {"Perfect",
                                    "Completed",
                                    "Failed",
                                    "Failed - Agent timed out",
                                    "Failed - Agent deviated from the route",
                                    "Failed - Agent got blocked",
                                    "Failed - TickRuntime",
                                    "Failed - Agent crashed",
                                    "Failed - Agent couldn't be set up",
                                    "Failed - Simulation crashed",
                                    "Failed - Agent's sensors were invalid"};
  for (const char* k : kStatuses)
    if (s == k) return true;
  return false;
}

double penalty_product(const std::array<int, kB2dInfractionKinds>& c, double outside_pct) {
  double p = 1.0;
  auto apply = [&p](int n, double f) {
    for (int i = 0; i < n; ++i) p *= f;
  };
  apply(c[kCollisionsPedestrian], B2dPenalty::kPedestrian);
  apply(c[kCollisionsVehicle], B2dPenalty::kVehicle);
  apply(c[kCollisionsLayout], B2dPenalty::kLayout);
  apply(c[kRedLight], B2dPenalty::kRedLight);
  apply(c[kStopInfraction], B2dPenalty::kStopSign);
  apply(c[kScenarioTimeouts], B2dPenalty::kScenarioTimeout);
  apply(c[kYieldEmergency], B2dPenalty::kYieldEmergency);
  if (c[kOutsideRouteLanes] > 0) p *= 1.0 - outside_pct / 100.0;
  return p;
}

bool parse_outside_lanes(const std::string& message, double* metres, double* percent) {
  std::istringstream in(message);
  std::vector<std::string> words;
  for (std::string w; in >> w;) words.push_back(w);
  if (words.size() < 11) return false;
  char* end = nullptr;
  double m = std::strtod(words[8].c_str(), &end);
  if (end == words[8].c_str() || *end) return false;
  const std::string& p = words[10];  // "(<pct>%"
  if (p.size() < 3 || p.front() != '(' || p.back() != '%') return false;
  std::string num = p.substr(1, p.size() - 2);
  double pct = std::strtod(num.c_str(), &end);
  if (end == num.c_str() || *end) return false;
  *metres = m;
  *percent = pct;
  return true;
}

namespace {

struct Check {
  std::string who;  // "route record RouteScenario_3_rep0"
  std::string error;
  bool fail(const std::string& what) {
    if (error.empty()) error = who + ": " + what;
    return false;
  }
};

bool parse_route_id(const std::string& id, int* index) {
  const std::string head = "RouteScenario_";
  if (id.rfind(head, 0) != 0) return false;
  size_t p = head.size(), q = p;
  while (q < id.size() && std::isdigit(static_cast<unsigned char>(id[q]))) ++q;
  if (q == p || q - p > 9) return false;
  if (id.compare(q, 4, "_rep") != 0) return false;
  size_t r = q + 4, s = r;
  while (s < id.size() && std::isdigit(static_cast<unsigned char>(id[s]))) ++s;
  if (s == r || s != id.size()) return false;
  *index = std::atoi(id.substr(p, q - p).c_str());
  return true;
}

}  // namespace

Result<RouteFigures> route_figures(const nlohmann::json& j) {
  RouteFigures f;
  Check ck{"route record", ""};
  if (!j.is_object()) return Status::error("route record: not a JSON object");
  auto get = [&](const nlohmann::json& obj, const std::string& path,
                 const char* key) -> const nlohmann::json* {
    auto it = obj.find(key);
    if (it == obj.end()) {
      ck.fail("field '" + (path.empty() ? std::string(key) : path + "." + key) + "' is missing");
      return nullptr;
    }
    return &*it;
  };
  auto str = [&](const nlohmann::json& obj, const std::string& path, const char* key,
                 std::string* out) {
    const nlohmann::json* v = get(obj, path, key);
    if (!v) return false;
    if (!v->is_string())
      return ck.fail("field '" + (path.empty() ? std::string(key) : path + "." + key) +
                     "' must be a string");
    *out = v->get<std::string>();
    return true;
  };
  auto num = [&](const nlohmann::json& obj, const std::string& path, const char* key, double* out) {
    const nlohmann::json* v = get(obj, path, key);
    if (!v) return false;
    if (!v->is_number() || !std::isfinite(v->get<double>()))
      return ck.fail("field '" + (path.empty() ? std::string(key) : path + "." + key) +
                     "' must be a finite number");
    *out = v->get<double>();
    return true;
  };
  auto fail = [&]() { return Status::error(ck.error); };

  if (!str(j, "", "route_id", &f.route_id)) return fail();
  ck.who = "route record " + f.route_id;
  if (!parse_route_id(f.route_id, &f.route_index))
    return Status::error("route record: field 'route_id' is '" + f.route_id +
                         "', expected RouteScenario_<id>_rep<k>");
  if (auto it = j.find("index"); it != j.end() && !it->is_number_integer())
    return ck.fail("field 'index' must be an integer"), fail();
  if (!str(j, "", "scenario_name", &f.scenario_name)) return fail();
  if (const auto* w = get(j, "", "weather_id"); !w)
    return fail();
  else if (!w->is_null() && !w->is_string())
    return ck.fail("field 'weather_id' must be a string or null"), fail();
  std::string save_name;
  if (!str(j, "", "save_name", &save_name)) return fail();
  if (!str(j, "", "status", &f.status)) return fail();
  if (!is_b2d_status(f.status))
    return ck.fail("field 'status' is '" + f.status + "', not a Bench2Drive status"), fail();
  const nlohmann::json* ni = get(j, "", "num_infractions");
  if (!ni) return fail();
  if (!ni->is_number_integer())
    return ck.fail("field 'num_infractions' must be an integer"), fail();
  f.num_infractions = ni->get<int>();

  const nlohmann::json* inf = get(j, "", "infractions");
  if (!inf) return fail();
  if (!inf->is_object()) return ck.fail("field 'infractions' must be an object"), fail();
  for (auto it = inf->begin(); it != inf->end(); ++it)
    if (b2d_infraction_index(it.key()) < 0)
      return ck.fail("field 'infractions." + it.key() + "' is not a Bench2Drive infraction key"),
             fail();
  std::vector<std::string> outside_msgs, min_speed_msgs;
  int total = 0;
  for (int k = 0; k < kB2dInfractionKinds; ++k) {
    const std::string path = std::string("infractions.") + kB2dInfractionKeys[k];
    const nlohmann::json* a = get(*inf, "infractions", kB2dInfractionKeys[k]);
    if (!a) return fail();
    if (!a->is_array()) return ck.fail("field '" + path + "' must be an array"), fail();
    for (const auto& s : *a) {
      if (!s.is_string()) return ck.fail("field '" + path + "' must hold strings only"), fail();
      if (k == kOutsideRouteLanes) outside_msgs.push_back(s.get<std::string>());
      if (k == kMinSpeedInfractions) min_speed_msgs.push_back(s.get<std::string>());
    }
    f.counts[k] = static_cast<int>(a->size());
    total += f.counts[k];
  }
  if (total != f.num_infractions)
    return ck.fail("field 'num_infractions' is " + std::to_string(f.num_infractions) +
                   ", expected " + std::to_string(total) + " (the strings in all 12 lists)"),
           fail();

  const nlohmann::json* sc = get(j, "", "scores");
  if (!sc) return fail();
  if (!sc->is_object()) return ck.fail("field 'scores' must be an object"), fail();
  if (!num(*sc, "scores", "score_route", &f.route_completion) ||
      !num(*sc, "scores", "score_penalty", &f.penalty) ||
      !num(*sc, "scores", "score_composed", &f.score))
    return fail();
  const nlohmann::json* meta = get(j, "", "meta");
  if (!meta) return fail();
  if (!meta->is_object()) return ck.fail("field 'meta' must be an object"), fail();
  if (!num(*meta, "meta", "route_length", &f.route_length) ||
      !num(*meta, "meta", "duration_game", &f.duration_game) ||
      !num(*meta, "meta", "duration_system", &f.duration_system))
    return fail();
  std::string town;
  if (!str(j, "", "town_name", &town)) return fail();

  // Our extras (absent in imported records).
  double event_outside_pct = -1;
  if (auto it = j.find("criticvla"); it != j.end()) {
    const nlohmann::json& c = *it;
    if (!c.is_object()) return ck.fail("field 'criticvla' must be an object"), fail();
    f.has_criticvla = true;
    auto opt_str = [&](const char* key, std::string* out) {
      auto v = c.find(key);
      if (v == c.end()) return true;
      if (!v->is_string())
        return ck.fail(std::string("field 'criticvla.") + key + "' must be a string");
      *out = v->get<std::string>();
      return true;
    };
    auto opt_int = [&](const char* key, int* out) {
      auto v = c.find(key);
      if (v == c.end()) return true;
      if (!v->is_number_integer())
        return ck.fail(std::string("field 'criticvla.") + key + "' must be an integer");
      *out = v->get<int>();
      return true;
    };
    if (!opt_str("scenario_type", &f.scenario_type) || !opt_int("attempt", &f.attempt) ||
        !opt_int("route_points", &f.route_points) ||
        !opt_int("first_junction_point", &f.first_junction_point))
      return fail();
    if (auto v = c.find("comfort"); v != c.end()) {
      if (!v->is_number()) return ck.fail("field 'criticvla.comfort' must be a number"), fail();
      f.comfort = v->get<double>();
      if (f.comfort < 0) f.comfort = -1;
      if (f.comfort > 1) return ck.fail("field 'criticvla.comfort' must be at most 1"), fail();
    }
    if (auto ev = c.find("events"); ev != c.end() && ev->is_array()) {
      for (const auto& e : *ev) {
        if (!e.is_object()) continue;
        auto k = e.find("kind"), v = e.find("value");
        if (k != e.end() && k->is_string() && *k == "outside_route_lanes" && v != e.end() &&
            v->is_number())
          event_outside_pct = v->get<double>();
      }
    }
  }
  if (f.scenario_type.empty()) {
    size_t us = f.scenario_name.rfind('_');
    f.scenario_type = us == std::string::npos ? f.scenario_name : f.scenario_name.substr(0, us);
  }

  // Consistency of the scores with the status and the lists.
  bool finished = f.status == "Completed" || f.status == "Perfect";
  if (f.route_completion < 0 || f.route_completion > 100)
    return ck.fail("field 'scores.score_route' is " + py_repr(f.route_completion) +
                   ", outside 0..100"),
           fail();
  if (f.penalty < 0 || f.penalty > 1)
    return ck.fail("field 'scores.score_penalty' is " + py_repr(f.penalty) + ", outside 0..1"),
           fail();
  if (finished != (f.route_completion >= 100))
    return ck.fail("field 'status' is '" + f.status + "' but score_route is " +
                   py_repr(f.route_completion)),
           fail();
  if (f.status == "Perfect" && f.num_infractions > 0)
    return ck.fail("field 'status' is 'Perfect' but the record has infractions"), fail();
  if (std::fabs(f.score - std::max(f.route_completion * f.penalty, 0.0)) > 1e-4)
    return ck.fail("field 'scores.score_composed' is " + py_repr(f.score) + ", expected " +
                   "score_route x score_penalty = " +
                   py_repr(py_round(f.route_completion * f.penalty, 6))),
           fail();
  if (!outside_msgs.empty()) {
    if (outside_msgs.size() > 1)
      return ck.fail("field 'infractions.outside_route_lanes' holds more than one entry"), fail();
    if (!parse_outside_lanes(outside_msgs[0], &f.outside_lanes_m, &f.outside_lanes_pct))
      return ck.fail("field 'infractions.outside_route_lanes' has an unreadable message '" +
                     outside_msgs[0] + "'"),
             fail();
    if (event_outside_pct >= 0) f.outside_lanes_pct = event_outside_pct;
  }
  double p = penalty_product(f.counts, f.outside_lanes_pct);
  if (std::fabs(p - f.penalty) > 1e-4)
    return ck.fail("field 'scores.score_penalty' is " + py_repr(f.penalty) + ", expected " +
                   py_repr(py_round(p, 6)) + " from the infraction lists"),
           fail();

  f.success = finished;
  for (int k = 0; k < kB2dInfractionKinds; ++k)
    if (k != kMinSpeedInfractions && f.counts[k] > 0) f.success = false;

  std::vector<double> values;
  for (const auto& m : min_speed_msgs) {
    double v = 0;
    if (!parse_min_speed_percent(m, &v))
      return ck.fail(
                 "field 'infractions.min_speed_infractions' has a message without a "
                 "percentage: '" +
                 m + "'"),
             fail();
    values.push_back(v);
  }
  f.efficiency = efficiency_route_value(values);
  return f;
}

}  // namespace cvla
