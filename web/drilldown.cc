#include "web/drilldown.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <set>
#include <vector>

#include "web/site.h"

namespace cvla::web {

namespace {

using H = std::string;

bool is_num(const nlohmann::json& j) { return j.is_number(); }

// Ego-centric view: the ego at (kCx, kCy) facing up, kScale px per metre.
constexpr double kW = 240, kHgt = 260, kCx = 120, kCy = 190, kScale = 4.4;

struct View {
  double x = 0, y = 0, yaw = 0;
  // World point -> SVG.
  std::pair<double, double> world(double px, double py) const {
    double dx = px - x, dy = py - y, c = std::cos(yaw), s = std::sin(yaw);
    return ego(dx * c + dy * s, -dx * s + dy * c);
  }
  // Ego-frame point (x forward, y left) -> SVG.
  static std::pair<double, double> ego(double fx, double ly) { return {kCx - ly * kScale, kCy - fx * kScale}; }
};

H points_attr(const std::vector<std::pair<double, double>>& pts) {
  H s;
  for (const auto& [x, y] : pts) s += fmt::format("{:.1f},{:.1f} ", x, y);
  return s;
}

std::vector<std::pair<double, double>> box(const View& v, double cx, double cy, double yaw, double hl, double hw) {
  std::vector<std::pair<double, double>> out;
  double c = std::cos(yaw), s = std::sin(yaw);
  for (auto [a, b] : {std::pair{hl, hw}, {-hl, hw}, {-hl, -hw}, {hl, -hw}})
    out.push_back(v.world(cx + a * c - b * s, cy + a * s + b * c));
  return out;
}

const char* kind_colour(const std::string& k) {
  if (k == "pedestrian") return "#d62728";
  if (k == "bicycle") return "#9467bd";
  if (k == "static") return "#7f7f7f";
  return "#1f77b4";
}

// Plan polyline (route points of a plan object) in the ego frame; empty when malformed.
std::vector<std::pair<double, double>> plan_points(const nlohmann::json& p, const char* key) {
  std::vector<std::pair<double, double>> out;
  if (!p.is_object() || !p.contains(key) || !p[key].is_array()) return out;
  out.push_back(View::ego(0, 0));
  for (const auto& q : p[key])
    if (q.is_array() && q.size() == 2 && is_num(q[0]) && is_num(q[1]))
      out.push_back(View::ego(q[0].get<double>(), q[1].get<double>()));
  return out;
}

H panel(const nlohmann::json& k, const nlohmann::json& route) {
  const auto& e = k["ego"];
  View v{e[0].get<double>(), e[1].get<double>(), e[2].get<double>()};
  H s = fmt::format("<figure class=\"kf\"><svg class=\"bev\" xmlns=\"http://www.w3.org/2000/svg\" viewBox=\"0 0 {} {}\" "
                    "width=\"{}\" height=\"{}\" role=\"img\" aria-label=\"Bird's-eye keyframe\">"
                    "<rect width=\"{}\" height=\"{}\" fill=\"#f4f4f0\"/>",
                    kW, kHgt, kW, kHgt, kW, kHgt);
  std::vector<std::pair<double, double>> rp;
  if (route.is_array())
    for (const auto& q : route)
      if (q.is_array() && q.size() == 2 && is_num(q[0]) && is_num(q[1]))
        rp.push_back(v.world(q[0].get<double>(), q[1].get<double>()));
  if (!rp.empty())
    s += "<polyline class=\"global-route\" fill=\"none\" stroke=\"#bbb\" stroke-width=\"14\" "
         "stroke-linejoin=\"round\" points=\"" + points_attr(rp) + "\"/>";
  if (k.contains("actors") && k["actors"].is_array())
    for (const auto& a : k["actors"]) {
      if (!a.is_array() || a.size() != 7 || !a[1].is_string()) continue;
      bool ok = true;
      for (int i = 2; i < 7; ++i) ok = ok && is_num(a[i]);
      if (!ok) continue;
      std::string kind = a[1].get<std::string>();
      s += fmt::format("<polygon class=\"actor\" fill=\"{}\" fill-opacity=\"0.75\" points=\"{}\"><title>{}</title></polygon>",
                       kind_colour(kind), points_attr(box(v, a[2], a[3], a[4], a[5], a[6])),
                       html_escape((a[0].is_string() ? a[0].get<std::string>() : std::string("?")) + " (" + kind + ")"));
    }
  s += fmt::format("<polygon class=\"ego\" fill=\"#2ca02c\" points=\"{}\"/>",
                   points_attr(box(v, v.x, v.y, v.yaw, is_num(e[3]) ? e[3].get<double>() : 2.45,
                                   is_num(e[4]) ? e[4].get<double>() : 0.93)));
  auto rough = plan_points(k.value("rough", nlohmann::json()), "route");
  auto plan = plan_points(k.value("plan", nlohmann::json()), "route");
  if (rough.size() > 1)
    s += "<polyline class=\"rough\" fill=\"none\" stroke=\"#ff7f0e\" stroke-width=\"2\" stroke-dasharray=\"4 3\" points=\"" +
         points_attr(rough) + "\"/>";
  if (plan.size() > 1)
    s += "<polyline class=\"plan\" fill=\"none\" stroke=\"#006400\" stroke-width=\"2\" points=\"" + points_attr(plan) +
         "\"/>";
  for (const auto& [x, y] : plan_points(k.value("plan", nlohmann::json()), "speed"))
    s += fmt::format("<circle cx=\"{:.1f}\" cy=\"{:.1f}\" r=\"1.6\" fill=\"#006400\"/>", x, y);
  std::string light = k.value("light", std::string());
  if (!light.empty())
    s += fmt::format("<circle class=\"light\" cx=\"{}\" cy=\"16\" r=\"8\" fill=\"{}\" stroke=\"#333\"/>", kW - 16,
                     light == "red" ? "#d62728" : light == "yellow" ? "#e6c200" : "#2ca02c");
  s += "</svg><figcaption>" +
       html_escape(fmt::format("t = {:.1f} s · {:.1f} m/s", k.value("t", 0.0), k.value("v", 0.0)));
  if (k.contains("event") && k["event"].is_string())
    s += " · <span class=\"bad\">" + html_escape(k["event"].get<std::string>()) + "</span>";
  s += "</figcaption>";
  if (k.contains("critique") && k["critique"].is_string())
    s += "<pre class=\"critique\">" + html_escape(k["critique"].get<std::string>()) + "</pre>";
  return s + "</figure>";
}

bool usable_keyframe(const nlohmann::json& k) {
  if (!k.is_object() || !k.contains("ego") || !k["ego"].is_array() || k["ego"].size() != 5) return false;
  for (const auto& x : k["ego"])
    if (!is_num(x)) return false;
  return true;
}

H speed_chart(const nlohmann::json& speed) {
  std::vector<std::pair<double, double>> tv;
  for (const auto& p : speed)
    if (p.is_array() && p.size() == 2 && is_num(p[0]) && is_num(p[1])) tv.emplace_back(p[0], p[1]);
  if (tv.size() < 2) return "<p>No speed samples.</p>";
  double tmax = std::max(tv.back().first, 1.0), vmax = 1.0;
  for (const auto& [t, v] : tv) vmax = std::max(vmax, v);
  vmax = std::ceil(vmax / 5.0) * 5.0;
  const double l = 40, w = 660, top = 10, h = 130;
  std::vector<std::pair<double, double>> pts;
  for (const auto& [t, v] : tv) pts.emplace_back(l + w * t / tmax, top + h - h * v / vmax);
  return fmt::format(
      "<svg id=\"speed-profile\" xmlns=\"http://www.w3.org/2000/svg\" viewBox=\"0 0 720 170\" width=\"720\" "
      "height=\"170\" role=\"img\" aria-label=\"Ego speed over time\">"
      "<line x1=\"{0}\" y1=\"{2}\" x2=\"{1}\" y2=\"{2}\" stroke=\"#444\"/>"
      "<line x1=\"{0}\" y1=\"{3}\" x2=\"{0}\" y2=\"{2}\" stroke=\"#444\"/>"
      "<text x=\"{0}\" y=\"{4}\" font-size=\"11\">0 s</text>"
      "<text x=\"{1}\" y=\"{4}\" font-size=\"11\" text-anchor=\"end\">{5:.1f} s</text>"
      "<text x=\"{6}\" y=\"{7}\" font-size=\"11\" text-anchor=\"end\">{8:.0f} m/s</text>"
      "<text x=\"{6}\" y=\"{2}\" font-size=\"11\" text-anchor=\"end\">0</text>"
      "<polyline fill=\"none\" stroke=\"#1f77b4\" stroke-width=\"1.5\" points=\"{9}\"/></svg>",
      l, l + w, top + h, top, top + h + 16, tmax, l - 4, top + 8, vmax, points_attr(pts));
}

}  // namespace

std::string keyframe_section(const nlohmann::json& frames) {
  if (!frames.is_object() || frames.value("version", 0) != 1)
    return "<h2>Keyframes</h2><p>No keyframes recorded for this route.</p>";
  H b = "<h2>Speed profile</h2><div class=\"wrap\">" +
        speed_chart(frames.contains("speed") && frames["speed"].is_array() ? frames["speed"] : nlohmann::json::array()) +
        "</div>";
  std::vector<const nlohmann::json*> kfs;
  if (frames.contains("keyframes") && frames["keyframes"].is_array())
    for (const auto& k : frames["keyframes"])
      if (usable_keyframe(k)) kfs.push_back(&k);
  b += "<h2>Keyframes</h2>";
  if (kfs.empty()) return b + "<p>No keyframes recorded for this route.</p>";
  std::set<size_t> pick;
  for (size_t i = 0; i < kfs.size() && pick.size() < size_t(kMaxPanels); ++i)
    if (kfs[i]->contains("event")) pick.insert(i);
  std::vector<size_t> rest;  // the others, evenly spaced over the route, first and last included
  for (size_t i = 0; i < kfs.size(); ++i)
    if (!pick.count(i)) rest.push_back(i);
  size_t room = std::min(kMaxPanels - pick.size(), rest.size());
  for (size_t j = 0; j < room; ++j)
    pick.insert(rest[room == rest.size() ? j : j * (rest.size() - 1) / std::max<size_t>(room - 1, 1)]);
  b += fmt::format("<p>{} of {} keyframes (one every {:.1f} s, plus collisions). Green: the executed plan "
                   "(route line, speed points); orange dashed: the rough Stage-1 plan; grey: the global route.</p>",
                   pick.size(), kfs.size(), frames.value("every_s", 0.0));
  b += "<div class=\"kfs\">";
  const nlohmann::json route = frames.contains("route") ? frames["route"] : nlohmann::json::array();
  for (size_t i : pick) b += panel(*kfs[i], route);
  return b + "</div>";
}

}  // namespace cvla::web
