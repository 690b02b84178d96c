#include "engine/criticdrive/annotate_io.h"

#include <fmt/format.h>

#include <cmath>
#include <istream>
#include <ostream>

namespace cvla::criticdrive {

namespace {

using json = nlohmann::json;
using ojson = nlohmann::ordered_json;

// Thrown inside the parser only; turned into a Status naming the field.
struct FieldError {
  std::string field, message;
};

[[noreturn]] void fail(const std::string& field, const std::string& msg) { throw FieldError{field, msg}; }

const char* type_name(const json& j) { return j.type_name(); }

double number(const json& j, const std::string& field) {
  if (!j.is_number()) fail(field, fmt::format("expected a number, got {}", type_name(j)));
  double v = j.get<double>();
  if (!std::isfinite(v)) fail(field, "not a finite number");
  return v;
}

double number_at_least(const json& j, const std::string& field, double lo, bool strict) {
  double v = number(j, field);
  if (strict ? !(v > lo) : !(v >= lo)) fail(field, fmt::format("must be {} {}, got {}", strict ? ">" : ">=", lo, v));
  return v;
}

const json* member(const json& obj, const char* key) {
  auto it = obj.find(key);
  return it == obj.end() ? nullptr : &*it;
}

const json& required(const json& obj, const char* key, const std::string& prefix) {
  const json* m = member(obj, key);
  if (!m) fail(prefix.empty() ? key : prefix + "." + key, "missing");
  return *m;
}

std::string join(const std::string& prefix, const char* key) { return prefix.empty() ? key : prefix + "." + key; }

void expect_object(const json& j, const std::string& field) {
  if (!j.is_object()) fail(field, fmt::format("expected an object, got {}", type_name(j)));
}

bool boolean(const json& j, const std::string& field) {
  if (!j.is_boolean()) fail(field, fmt::format("expected true or false, got {}", type_name(j)));
  return j.get<bool>();
}

// A point [x, y] (dims 2) or a pose [x, y, yaw] (dims 3).
void point(const json& j, const std::string& field, int dims, double* out) {
  if (!j.is_array() || static_cast<int>(j.size()) != dims)
    fail(field, fmt::format("expected [{}]", dims == 2 ? "x, y" : "x, y, yaw"));
  for (int i = 0; i < dims; ++i) out[i] = number(j[i], field);
}

template <size_t N>
void points(const json& j, const std::string& field, std::array<Vec2, N>& out) {
  if (!j.is_array()) fail(field, fmt::format("expected an array of {} [x, y] points, got {}", N, type_name(j)));
  if (j.size() != N) fail(field, fmt::format("expected {} points, got {}", N, j.size()));
  for (size_t i = 0; i < N; ++i) {
    double v[2];
    point(j[i], fmt::format("{}[{}]", field, i), 2, v);
    out[i] = Vec2(v[0], v[1]);
  }
}

void plan(const json& j, const std::string& field, Plan* p) {
  expect_object(j, field);
  points(required(j, "route", field), join(field, "route"), p->route);
  points(required(j, "speed", field), join(field, "speed"), p->speed);
}

ParsedInput parse(const json& j) {
  ParsedInput out;
  CriticInput& in = out.input;
  if (!j.is_object()) fail("(line)", fmt::format("expected a JSON object, got {}", type_name(j)));
  plan(required(j, "rough", ""), "rough", &in.rough);
  plan(required(j, "expert", ""), "expert", &in.expert);

  const json& ego = required(j, "ego", "");
  expect_object(ego, "ego");
  in.ego_speed = number_at_least(required(ego, "speed", "ego"), "ego.speed", 0.0, false);
  in.speed_limit = number_at_least(required(ego, "speed_limit", "ego"), "ego.speed_limit", 0.0, true);
  double length = 4.9, width = 1.86;
  if (const json* m = member(ego, "length")) length = number_at_least(*m, "ego.length", 0.0, true);
  if (const json* m = member(ego, "width")) width = number_at_least(*m, "ego.width", 0.0, true);
  if (const json* m = member(ego, "wheelbase")) in.wheelbase = number_at_least(*m, "ego.wheelbase", 0.0, true);
  in.ego_half_length = 0.5 * length;
  in.ego_half_width = 0.5 * width;

  if (const json* acts = member(j, "actors")) {
    if (!acts->is_array()) fail("actors", fmt::format("expected an array, got {}", type_name(*acts)));
    in.actors.reserve(acts->size());
    for (size_t i = 0; i < acts->size(); ++i) {
      const json& a = (*acts)[i];
      const std::string f = fmt::format("actors[{}]", i);
      expect_object(a, f);
      CriticActor c;
      const json& id = required(a, "id", f);
      if (id.is_string()) c.id = id.get<std::string>();
      else if (id.is_number_integer()) c.id = id.dump();
      else fail(f + ".id", fmt::format("expected a number or a string, got {}", type_name(id)));
      out.ids.push_back(id);
      const json& cls = required(a, "class", f);
      if (!cls.is_string() || !parse_actor_class(cls.get<std::string>(), &c.cls))
        fail(f + ".class", fmt::format("unknown class {} (expected vehicle, pedestrian, bicycle or static)", cls.dump()));
      c.dynamic = c.cls != ActorClass::Static;
      if (const json* m = member(a, "dynamic")) c.dynamic = boolean(*m, f + ".dynamic");
      c.half_length = 0.5 * number_at_least(required(a, "length", f), f + ".length", 0.0, true);
      c.half_width = 0.5 * number_at_least(required(a, "width", f), f + ".width", 0.0, true);
      const json& fut = required(a, "future", f);
      if (!fut.is_array()) fail(f + ".future", fmt::format("expected an array of 10 [x, y, yaw], got {}", type_name(fut)));
      if (fut.size() != kSpeedPoints) fail(f + ".future", fmt::format("expected {} poses, got {}", kSpeedPoints, fut.size()));
      for (int k = 0; k < kSpeedPoints; ++k) {
        double v[3];
        point(fut[k], fmt::format("{}.future[{}]", f, k), 3, v);
        c.future[k].p = Vec2(v[0], v[1]);
        c.future[k].yaw = v[2];
      }
      if (const json* m = member(a, "now")) {
        double v[3];
        point(*m, f + ".now", 3, v);
        c.now.p = Vec2(v[0], v[1]);
        c.now.yaw = v[2];
      } else {
        c.now.p = 2.0 * c.future[0].p - c.future[1].p;
        c.now.yaw = c.future[0].yaw;
      }
      in.actors.push_back(std::move(c));
    }
  }

  if (const json* m = member(j, "traffic_light")) {
    bool ok = false;
    if (m->is_string())
      for (LightColor c : {LightColor::None, LightColor::Red, LightColor::Yellow, LightColor::Green})
        if (m->get<std::string>() == to_string(c)) in.traffic_light = c, ok = true;
    if (!ok) fail("traffic_light", fmt::format("unknown value {} (expected red, yellow, green or none)", m->dump()));
  }
  if (const json* m = member(j, "stop_sign")) in.stop_sign = boolean(*m, "stop_sign");

  Weather& w = in.weather;
  w.precipitation = 0;
  w.fog_density = 0;
  w.wetness = 0;
  w.sun_altitude = 90;
  if (const json* wj = member(j, "weather")) {
    expect_object(*wj, "weather");
    if (const json* m = member(*wj, "rain")) w.precipitation = number_at_least(*m, "weather.rain", 0.0, false);
    if (const json* m = member(*wj, "fog")) w.fog_density = number_at_least(*m, "weather.fog", 0.0, false);
    if (const json* m = member(*wj, "wetness")) w.wetness = number_at_least(*m, "weather.wetness", 0.0, false);
    if (const json* m = member(*wj, "night")) w.sun_altitude = boolean(*m, "weather.night") ? -30.0 : 90.0;
  }

  if (const json* lj = member(j, "lanes")) {
    if (!lj->is_array()) fail("lanes", fmt::format("expected an array, got {}", type_name(*lj)));
    auto map = std::make_unique<LaneMap>();
    for (size_t i = 0; i < lj->size(); ++i) {
      const json& l = (*lj)[i];
      const std::string f = fmt::format("lanes[{}]", i);
      expect_object(l, f);
      Lane lane;
      lane.id = fmt::format("lane{}", i);
      lane.edge_id = lane.id;
      const json& kind = required(l, "kind", f);
      bool ok = false;
      if (kind.is_string())
        for (LaneKind k : {LaneKind::Driving, LaneKind::Sidewalk, LaneKind::Parking, LaneKind::Bike})
          if (kind.get<std::string>() == to_string(k)) lane.kind = k, ok = true;
      if (!ok) fail(f + ".kind", fmt::format("unknown kind {} (expected driving, sidewalk, parking or bike)", kind.dump()));
      lane.width = number_at_least(required(l, "width", f), f + ".width", 0.0, true);
      if (const json* m = member(l, "junction")) lane.in_junction = boolean(*m, f + ".junction");
      const json& c = required(l, "center", f);
      if (!c.is_array() || c.size() < 2) fail(f + ".center", "expected at least 2 [x, y] points");
      std::vector<Vec2> pts;
      for (size_t k = 0; k < c.size(); ++k) {
        double v[2];
        point(c[k], fmt::format("{}.center[{}]", f, k), 2, v);
        pts.emplace_back(v[0], v[1]);
      }
      lane.shape = Polyline(std::move(pts));
      map->add(std::move(lane));
    }
    map->build();
    in.lanes = map.get();
    in.lane_pose = Pose2{};
    out.lanes = std::move(map);
  }
  return out;
}

ojson pose_json(const PoseAt& p) { return ojson::array({p.p.x(), p.p.y(), p.yaw}); }

ojson number_or_null(double v) { return std::isfinite(v) ? ojson(v) : ojson(nullptr); }

}  // namespace

Result<ParsedInput> parse_annotate_input(const json& j) {
  try {
    return parse(j);
  } catch (const FieldError& e) {
    return Status::error(fmt::format("field '{}': {}", e.field, e.message));
  } catch (const json::exception& e) {
    return Status::error(fmt::format("unreadable value: {}", e.what()));
  }
}

Result<ParsedInput> parse_annotate_line(const std::string& line) {
  json j;
  try {
    j = json::parse(line);
  } catch (const json::exception& e) {
    std::string m = e.what();
    // "[json.exception.parse_error.101] parse error at line 1, column 5: ..." -> after "] ".
    auto p = m.find("] ");
    if (p != std::string::npos) m = m.substr(p + 2);
    return Status::error(fmt::format("not valid JSON: {}", m));
  }
  return parse_annotate_input(j);
}

ojson annotation_to_json(const ParsedInput& pin, const Critique& c) {
  const CriticInput& in = pin.input;
  auto id_of = [&](int i) -> ojson {
    if (i < static_cast<int>(pin.ids.size())) return ojson::parse(pin.ids[i].dump());
    return ojson(in.actors[i].id);
  };
  ojson o;
  ojson risks;
  for (int i = 0; i < kRiskCount; ++i) risks[risk_name(i)] = c.risks[i];
  o["risks"] = risks;
  o["context"] = {{"complex", c.complex}, {"adverse", c.adverse}, {"rule_violation", c.rule_violation}};
  o["suggestion"] = {{"longitudinal", c.longitudinal}, {"lateral", c.lateral}};
  o["text"] = c.text;
  o["q"] = c.q;
  const auto& L = c.lat;
  const auto& G = c.lon;
  const auto& C = c.col;
  const auto& E = c.env;
  ojson d;
  d["lateral"] = {{"heading_rough_deg", L.heading_rough_deg},
                  {"heading_expert_deg", L.heading_expert_deg},
                  {"angle_deg", L.angle_deg},
                  {"angle_threshold_deg", kAngleThresholdDeg},
                  {"angle_risk", L.angle_risk},
                  {"max_cross_track_m", L.max_cte},
                  {"max_cross_track_point", L.max_cte_index + 1},
                  {"cross_track_threshold_m", kRouteOffsetThreshold},
                  {"offset_risk", L.offset_risk},
                  {"topology_rough", to_string(L.topology_rough)},
                  {"topology_expert", to_string(L.topology_expert)},
                  {"turn_rough_deg", L.turn_rough_deg},
                  {"turn_expert_deg", L.turn_expert_deg},
                  {"lateral_rough_m", L.lateral_rough},
                  {"lateral_expert_m", L.lateral_expert},
                  {"topology_risk", L.topology_risk},
                  {"offset_mean_m", L.offset_mean},
                  {"offset_side", to_string(L.offset_side)}};
  d["longitudinal"] = {{"speed_now", G.speed_now},
                       {"speed_limit", G.speed_limit},
                       {"limit_risk", G.limit_risk},
                       {"v_rough", G.v_rough},
                       {"v_expert", G.v_expert},
                       {"avg_rough", G.avg_rough},
                       {"avg_expert", G.avg_expert},
                       {"avg_rel", number_or_null(G.avg_rel)},
                       {"avg_abs", G.avg_abs},
                       {"avg_risk", G.avg_risk},
                       {"future_rough", G.future_rough},
                       {"future_expert", G.future_expert},
                       {"future_rel", number_or_null(G.future_rel)},
                       {"future_abs", G.future_abs},
                       {"future_risk", G.future_risk},
                       {"slope_rough", G.slope_rough},
                       {"slope_expert", G.slope_expert},
                       {"intent_rough", to_string(G.intent_rough)},
                       {"intent_expert", to_string(G.intent_expert)},
                       {"intent_risk", G.intent_risk}};
  ojson col;
  if (C.hit)
    col["hit"] = {{"id", id_of(C.actor)},
                  {"class", to_string(in.actors[C.actor].cls)},
                  {"time", C.time},
                  {"distance_now", C.distance_now}};
  else
    col["hit"] = nullptr;
  ojson boxes = ojson::array();
  for (const auto& p : C.ego) boxes.push_back(pose_json(p));
  col["ego_poses"] = boxes;
  col["pairs"] = C.pairs;
  col["box_tests"] = C.box_tests;
  col["model"] = "kinematic bicycle, pure pursuit, 0.05 s; 2-D boxes (flat road: height adds nothing)";
  d["collision"] = col;
  ojson env;
  env["nearest_pedestrian_m"] = number_or_null(E.nearest_pedestrian);
  env["pedestrian_id"] = E.pedestrian_actor >= 0 ? id_of(E.pedestrian_actor) : ojson(nullptr);
  env["stop_sign"] = in.stop_sign;
  env["traffic_light"] = to_string(in.traffic_light);
  env["dynamic_participants"] = E.dynamic_participants;
  env["rain"] = E.rain;
  env["fog"] = E.fog;
  env["night"] = E.night;
  env["wetness"] = in.weather.wetness;
  env["lanes_checked"] = E.lanes_checked;
  if (E.violation_index >= 0)
    env["rule_violation"] = {{"point", E.violation_index + 1}, {"zone", to_string(E.violation_zone)}};
  else
    env["rule_violation"] = nullptr;
  d["environment"] = env;
  o["detail"] = d;
  return o;
}

Status annotate_stream(std::istream& in, std::ostream& out, AnnotateFormat format, long* written) {
  std::string line;
  long n = 0, lineno = 0;
  Critique c;
  Status result;
  while (std::getline(in, line)) {
    ++lineno;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.find_first_not_of(" \t") == std::string::npos) continue;
    auto parsed = parse_annotate_line(line);
    if (!parsed) {
      result = Status::error(fmt::format("line {}: {}", lineno, parsed.message()));
      break;
    }
    annotate(parsed->input, &c);
    if (format == AnnotateFormat::Json)
      out << annotation_to_json(*parsed, c).dump() << '\n';
    else
      out << c.text << '\n' << detail_text(parsed->input, c) << "\n\n";
    out.flush();
    ++n;
  }
  out.flush();
  if (written) *written = n;
  if (result.is_ok() && in.bad()) return Status::error(fmt::format("line {}: read error", lineno + 1));
  return result;
}

}  // namespace cvla::criticdrive
