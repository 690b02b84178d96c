#include "sim/route_record.h"

#include <algorithm>
#include <cmath>
#include <ctime>

#include "core/clock.h"
#include "core/pyround.h"

namespace cvla {

namespace {

// Position of a criterion in route_scenario.py's list (the order statistics_manager.py visits
// the events in); the route timeout is read first, from the timeout node.
int criterion_rank(InfractionKind k) {
  switch (k) {
    case InfractionKind::RouteTimeout: return 0;
    case InfractionKind::OutsideRouteLanes: return 1;
    case InfractionKind::CollisionLayout:
    case InfractionKind::CollisionPedestrian:
    case InfractionKind::CollisionVehicle: return 2;
    case InfractionKind::RedLight: return 3;
    case InfractionKind::StopSign: return 4;
    case InfractionKind::MinSpeed: return 5;
    case InfractionKind::RouteDeviation: return 6;
    case InfractionKind::VehicleBlocked: return 7;
    case InfractionKind::YieldEmergency: return 8;
    case InfractionKind::ScenarioTimeout: return 9;
  }
  return 10;
}

// The multiplicative factor of one event (1 for the kinds without a penalty).
double penalty_factor(const InfractionEvent& e) {
  switch (e.kind) {
    case InfractionKind::CollisionPedestrian: return b2d::kPenaltyPedestrian;
    case InfractionKind::CollisionVehicle: return b2d::kPenaltyVehicle;
    case InfractionKind::CollisionLayout: return b2d::kPenaltyLayout;
    case InfractionKind::RedLight: return b2d::kPenaltyRedLight;
    case InfractionKind::StopSign: return b2d::kPenaltyStopSign;
    case InfractionKind::ScenarioTimeout: return b2d::kPenaltyScenarioTimeout;
    case InfractionKind::YieldEmergency: return b2d::kPenaltyYieldEmergency;
    case InfractionKind::OutsideRouteLanes: return 1 - e.value / 100;  // 'increases', base 0
    case InfractionKind::MinSpeed:                                      // 'unused'
    case InfractionKind::RouteDeviation:
    case InfractionKind::VehicleBlocked:
    case InfractionKind::RouteTimeout: return 1.0;
  }
  return 1.0;
}

const char* end_message(RouteEnd e) {
  switch (e) {
    case RouteEnd::Deviated: return "Agent deviated from the route";
    case RouteEnd::Blocked: return "Agent got blocked";
    case RouteEnd::RouteTimeout: return "Agent timed out";
    case RouteEnd::TickCap: return "TickRuntime";
    case RouteEnd::AgentCrashed: return "Agent crashed";
    case RouteEnd::SimulationCrashed: return "Simulation crashed";
    case RouteEnd::AgentSetupFailed: return "Agent couldn't be set up";
    case RouteEnd::Running:
    case RouteEnd::Completed: return "";
  }
  return "";
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Derived fields

std::string RouteRecord::route_id() const {
  return "RouteScenario_" + std::to_string(route_index) + "_rep0";
}

std::string RouteRecord::save_name() const {
  std::string stamp = "00_00_00_00_00";
  const std::string& w = wall_time;  // YYYY-MM-DDTHH:MM:SS
  if (w.size() >= 19 && w[4] == '-' && w[7] == '-' && w[10] == 'T' && w[13] == ':' && w[16] == ':')
    stamp = w.substr(5, 2) + "_" + w.substr(8, 2) + "_" + w.substr(11, 2) + "_" + w.substr(14, 2) +
            "_" + w.substr(17, 2);
  return route_id() + "_" + town + "_" + scenario_name + "_" +
         (weather_id.empty() ? std::string("None") : weather_id) + "_" + stamp;
}

std::vector<InfractionEvent> RouteRecord::ordered_events() const {
  std::vector<InfractionEvent> v = events;
  std::stable_sort(v.begin(), v.end(), [](const InfractionEvent& a, const InfractionEvent& b) {
    if (a.source != b.source) return a.source < b.source;
    return criterion_rank(a.kind) < criterion_rank(b.kind);
  });
  return v;
}

std::vector<std::string> RouteRecord::messages(InfractionKind k) const {
  std::vector<std::string> out;
  for (const auto& e : ordered_events())
    if (e.kind == k) out.push_back(e.message);
  return out;
}

std::string RouteRecord::failure_message() const {
  std::string msg = end_message(end);
  for (const auto& e : events)
    if (e.kind == InfractionKind::RouteTimeout) msg = "Agent timed out";
  for (const auto& e : ordered_events()) {
    if (e.kind == InfractionKind::RouteDeviation) msg = "Agent deviated from the route";
    if (e.kind == InfractionKind::VehicleBlocked) msg = "Agent got blocked";
  }
  return msg;
}

int RouteRecord::num_infractions() const { return static_cast<int>(events.size()); }

std::string RouteRecord::status() const {
  if (route_completion >= 100) return num_infractions() > 0 ? "Completed" : "Perfect";
  std::string msg = failure_message();
  return msg.empty() ? "Failed" : "Failed - " + msg;
}

double RouteRecord::penalty() const {
  double p = 1.0;
  for (const auto& e : ordered_events()) p *= penalty_factor(e);
  return p;
}

double RouteRecord::score() const {
  return py_round(std::max(route_completion * penalty(), 0.0), b2d::kScoreDigits);
}

bool RouteRecord::success() const {
  std::string s = status();
  if (s != "Completed" && s != "Perfect") return false;
  for (const auto& e : events)
    if (e.kind != InfractionKind::MinSpeed) return false;
  return true;
}

double route_efficiency(const std::vector<double>& values) {
  double sum = 0;
  int n = 0;
  for (double v : values) {
    if (v > b2d::kEfficiencyMaxValue) continue;
    sum += v;
    ++n;
  }
  return n ? sum / n : -1.0;
}

RouteRecord make_record(const RouteCriteria& c, const RouteRecord& base) {
  RouteRecord r = base;
  r.end = c.end();
  r.route_completion = c.route_completion();
  r.events = c.events();
  r.route_length = c.route().length();
  r.ticks = c.ticks();
  r.duration_game = c.game_time();
  r.efficiency = route_efficiency(c.min_speed_values());
  return r;
}

std::string wall_time_now() { return local_now(); }

// ---------------------------------------------------------------------------------------------
// JSON out

nlohmann::ordered_json to_b2d_json(const RouteRecord& r, int index) {
  using oj = nlohmann::ordered_json;
  oj j;
  j["index"] = index;
  j["route_id"] = r.route_id();
  j["scenario_name"] = r.scenario_name;
  j["weather_id"] = r.weather_id.empty() ? oj(nullptr) : oj(r.weather_id);
  j["save_name"] = r.save_name();
  j["status"] = r.status();
  j["num_infractions"] = r.num_infractions();
  oj inf = oj::object();
  for (InfractionKind k : all_infraction_kinds()) inf[json_key(k)] = r.messages(k);
  j["infractions"] = inf;
  oj scores = oj::object();
  if (r.route_completion >= 100)
    scores["score_route"] = 100;  // B2D's int 100 on success
  else
    scores["score_route"] = py_round(r.route_completion, b2d::kScoreDigits);
  scores["score_penalty"] = py_round(r.penalty(), b2d::kScoreDigits);
  scores["score_composed"] = r.score();
  j["scores"] = scores;
  oj meta = oj::object();
  meta["route_length"] = py_round(r.route_length, b2d::kMetaDigits);
  meta["duration_game"] = py_round(r.duration_game, b2d::kMetaDigits);
  meta["duration_system"] = py_round(r.duration_system, b2d::kMetaDigits);
  j["meta"] = meta;
  j["town_name"] = r.town;
  return j;
}

nlohmann::ordered_json to_json(const RouteRecord& r) {
  using oj = nlohmann::ordered_json;
  oj j = to_b2d_json(r, r.route_index);
  oj c = oj::object();
  c["suite"] = r.suite;
  c["route_index"] = r.route_index;
  c["scenario_type"] = r.scenario_type;
  c["seed"] = r.seed;
  c["agent"] = r.agent;
  c["config_hash"] = r.config_hash;
  c["end"] = to_string(r.end);
  c["efficiency"] = r.efficiency;
  c["comfort"] = r.comfort;
  c["ticks"] = r.ticks;
  c["attempt"] = r.attempt;
  c["route_points"] = r.route_points;
  c["first_junction_point"] = r.first_junction_point;
  c["code_version"] = r.code_version;
  oj ev = oj::array();
  for (const auto& e : r.events) {
    oj x = oj::object();
    x["kind"] = json_key(e.kind);
    x["time"] = e.time;
    x["x"] = e.where.x();
    x["y"] = e.where.y();
    x["other_id"] = e.other_id;
    x["value"] = e.value;
    x["source"] = e.source;
    x["message"] = e.message;
    ev.push_back(std::move(x));
  }
  c["events"] = std::move(ev);
  c["agent_stats"] = oj(r.agent_stats);
  c["wall_time"] = r.wall_time;
  j["criticvla"] = std::move(c);
  return j;
}

// ---------------------------------------------------------------------------------------------
// JSON in

namespace {

template <class J>
class Reader {
 public:
  std::string error;

  // The member `key` of object `obj` at `path`, or null (error set) when missing.
  const J* member(const J& obj, const std::string& path, const char* key) {
    if (!error.empty()) return nullptr;
    auto it = obj.find(key);
    if (it == obj.end()) {
      fail(path, key, "is missing");
      return nullptr;
    }
    return &*it;
  }
  const J* object(const J& obj, const std::string& path, const char* key) {
    const J* v = member(obj, path, key);
    if (v && !v->is_object()) return fail(path, key, "must be an object"), nullptr;
    return v;
  }
  const J* array(const J& obj, const std::string& path, const char* key) {
    const J* v = member(obj, path, key);
    if (v && !v->is_array()) return fail(path, key, "must be an array"), nullptr;
    return v;
  }
  void str(const J& obj, const std::string& path, const char* key, std::string& out) {
    const J* v = member(obj, path, key);
    if (!v) return;
    if (!v->is_string()) return fail(path, key, "must be a string");
    out = v->template get<std::string>();
  }
  void num(const J& obj, const std::string& path, const char* key, double& out) {
    const J* v = member(obj, path, key);
    if (!v) return;
    if (!v->is_number()) return fail(path, key, "must be a number");
    out = v->template get<double>();
  }
  void integer(const J& obj, const std::string& path, const char* key, int& out) {
    const J* v = member(obj, path, key);
    if (!v) return;
    if (!v->is_number_integer()) return fail(path, key, "must be an integer");
    out = v->template get<int>();
  }
  void unsigned_integer(const J& obj, const std::string& path, const char* key, uint64_t& out) {
    const J* v = member(obj, path, key);
    if (!v) return;
    if (v->is_number_unsigned()) {
      out = v->template get<uint64_t>();
    } else if (v->is_number_integer() && v->template get<int64_t>() >= 0) {
      out = static_cast<uint64_t>(v->template get<int64_t>());
    } else {
      fail(path, key, "must be a non-negative integer");
    }
  }
  void fail(const std::string& path, const std::string& key, const std::string& what) {
    if (error.empty())
      error = "route record: field '" + (path.empty() ? key : path + "." + key) + "' " + what;
  }
};

template <class J>
Result<RouteRecord> record_from_json_impl(const J& j) {
  Reader<J> rd;
  RouteRecord r;
  if (!j.is_object()) return Status::error("route record: not a JSON object");

  int index = 0;
  std::string route_id, save_name, status;
  int num_infractions = 0;
  rd.integer(j, "", "index", index);
  rd.str(j, "", "route_id", route_id);
  rd.str(j, "", "scenario_name", r.scenario_name);
  if (const J* w = rd.member(j, "", "weather_id")) {
    if (w->is_null()) r.weather_id.clear();
    else if (w->is_string()) r.weather_id = w->template get<std::string>();
    else rd.fail("", "weather_id", "must be a string or null");
  }
  rd.str(j, "", "save_name", save_name);
  rd.str(j, "", "status", status);
  rd.integer(j, "", "num_infractions", num_infractions);
  const J* inf = rd.object(j, "", "infractions");
  std::vector<std::vector<std::string>> lists(kInfractionKinds);
  if (inf) {
    for (InfractionKind k : all_infraction_kinds()) {
      const J* a = rd.array(*inf, "infractions", json_key(k));
      if (!a) break;
      for (const auto& s : *a) {
        if (!s.is_string()) {
          rd.fail("infractions", json_key(k), "must hold strings only");
          break;
        }
        lists[static_cast<int>(k)].push_back(s.template get<std::string>());
      }
    }
    if (rd.error.empty() && inf->size() != static_cast<size_t>(kInfractionKinds)) {
      for (auto it = inf->begin(); it != inf->end(); ++it)
        if (!infraction_kind_from_key(it.key())) {
          rd.fail("infractions", it.key(), "is not a Bench2Drive infraction key");
          break;
        }
    }
  }
  double score_route = 0, score_penalty = 0, score_composed = 0;
  if (const J* sc = rd.object(j, "", "scores")) {
    rd.num(*sc, "scores", "score_route", score_route);
    rd.num(*sc, "scores", "score_penalty", score_penalty);
    rd.num(*sc, "scores", "score_composed", score_composed);
  }
  if (const J* m = rd.object(j, "", "meta")) {
    rd.num(*m, "meta", "route_length", r.route_length);
    rd.num(*m, "meta", "duration_game", r.duration_game);
    rd.num(*m, "meta", "duration_system", r.duration_system);
  }
  rd.str(j, "", "town_name", r.town);

  const std::string cp = "criticvla";
  if (const J* c = rd.object(j, "", "criticvla")) {
    rd.str(*c, cp, "suite", r.suite);
    rd.integer(*c, cp, "route_index", r.route_index);
    rd.str(*c, cp, "scenario_type", r.scenario_type);
    rd.unsigned_integer(*c, cp, "seed", r.seed);
    rd.str(*c, cp, "agent", r.agent);
    rd.str(*c, cp, "config_hash", r.config_hash);
    std::string end;
    rd.str(*c, cp, "end", end);
    if (rd.error.empty()) {
      auto e = route_end_from_string(end);
      if (!e) rd.fail(cp, "end", "has an unknown value '" + end + "'");
      else r.end = *e;
    }
    rd.num(*c, cp, "efficiency", r.efficiency);
    rd.num(*c, cp, "comfort", r.comfort);
    rd.integer(*c, cp, "ticks", r.ticks);
    rd.integer(*c, cp, "attempt", r.attempt);
    rd.integer(*c, cp, "route_points", r.route_points);
    rd.integer(*c, cp, "first_junction_point", r.first_junction_point);
    rd.str(*c, cp, "code_version", r.code_version);
    if (const J* ev = rd.array(*c, cp, "events")) {
      for (size_t i = 0; i < ev->size() && rd.error.empty(); ++i) {
        const J& x = (*ev)[i];
        const std::string ep = cp + ".events[" + std::to_string(i) + "]";
        if (!x.is_object()) {
          rd.fail(cp, "events[" + std::to_string(i) + "]", "must be an object");
          break;
        }
        InfractionEvent e;
        std::string kind;
        double ex = 0, ey = 0;
        rd.str(x, ep, "kind", kind);
        if (rd.error.empty()) {
          auto k = infraction_kind_from_key(kind);
          if (!k) rd.fail(ep, "kind", "has an unknown value '" + kind + "'");
          else e.kind = *k;
        }
        rd.num(x, ep, "time", e.time);
        rd.num(x, ep, "x", ex);
        rd.num(x, ep, "y", ey);
        rd.str(x, ep, "other_id", e.other_id);
        rd.num(x, ep, "value", e.value);
        rd.integer(x, ep, "source", e.source);
        if (rd.error.empty() && e.source != 0 && e.source != 1)
          rd.fail(ep, "source", "must be 0 or 1");
        rd.str(x, ep, "message", e.message);
        e.where = Vec2(ex, ey);
        r.events.push_back(std::move(e));
      }
    }
    if (const J* st = rd.object(*c, cp, "agent_stats")) r.agent_stats = nlohmann::json(*st);
    rd.str(*c, cp, "wall_time", r.wall_time);
  }
  if (!rd.error.empty()) return Status::error(rd.error);

  // Derived fields must agree with the recomputed ones.
  r.route_completion = score_route;
  auto mismatch = [](const std::string& field, const std::string& have, const std::string& want) {
    return Status::error("route record: field '" + field + "' is '" + have + "', expected '" +
                         want + "' from the other fields");
  };
  if (route_id != r.route_id()) return mismatch("route_id", route_id, r.route_id());
  if (save_name != r.save_name()) return mismatch("save_name", save_name, r.save_name());
  for (InfractionKind k : all_infraction_kinds())
    if (lists[static_cast<int>(k)] != r.messages(k))
      return Status::error(std::string("route record: field 'infractions.") + json_key(k) +
                           "' does not match criticvla.events");
  if (num_infractions != r.num_infractions())
    return mismatch("num_infractions", std::to_string(num_infractions),
                    std::to_string(r.num_infractions()));
  if (status != r.status()) return mismatch("status", status, r.status());
  if (score_penalty != py_round(r.penalty(), b2d::kScoreDigits))
    return mismatch("scores.score_penalty", py_repr(score_penalty),
                    py_repr(py_round(r.penalty(), b2d::kScoreDigits)));
  if (score_composed != r.score())
    return mismatch("scores.score_composed", py_repr(score_composed), py_repr(r.score()));
  return r;
}

}  // namespace

Result<RouteRecord> record_from_json(const nlohmann::json& j) { return record_from_json_impl(j); }

Result<RouteRecord> record_from_json(const nlohmann::ordered_json& j) {
  return record_from_json_impl(j);
}

}  // namespace cvla
