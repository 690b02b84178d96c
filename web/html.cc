#include "web/html.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <fstream>

#include "web/site.h"

namespace cvla::web {

namespace {

const char* kCss =
    "body{font-family:system-ui,sans-serif;margin:0 auto;max-width:1100px;padding:8px;color:#222}"
    "table{border-collapse:collapse;margin:8px 0;font-size:14px}"
    "td,th{border:1px solid #ccc;padding:3px 6px;text-align:right}"
    "td:first-child,th:first-child{text-align:left}"
    ".wrap{overflow-x:auto;max-width:100%}"
    "tr.ref td{background:#f3f3f3;font-style:italic}"
    ".inc{color:#b00;font-weight:bold}.bad{color:#b00;font-weight:bold}"
    "svg{max-width:100%;height:auto}"
    ".kfs{display:flex;flex-wrap:wrap;gap:8px}.kf{margin:0;width:240px}.kf figcaption{font-size:12px}"
    ".critique{white-space:pre-wrap;font-size:11px;background:#f7f7f7;padding:4px;margin:2px 0}"
    ".holds{color:#070;font-weight:bold}.fails{color:#b00;font-weight:bold}"
    ".unclear{color:#a60;font-weight:bold}.notrun{color:#777;font-weight:bold}"
    ".front{display:flex;flex-wrap:wrap;gap:16px;align-items:flex-start}.front main{flex:3 1 560px}"
    ".front aside{flex:1 1 280px;border:1px solid #ddd;padding:6px}"
    ".camp{margin:0 0 14px 0}.camp h2{font-size:17px;margin:4px 0}.note{color:#555;font-size:12px}";

const char* kPalette[] = {"#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f"};

}  // namespace

std::string page(const std::string& title, const std::string& body) {
  return "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
         "<meta name=\"viewport\" content=\"width=device-width,initial-scale=1\">"
         "<title>" +
         html_escape(title) + "</title><style>" + kCss + "</style></head><body>\n" + body + "\n</body></html>\n";
}

Status write_file(const std::string& path, const std::string& text) {
  std::ofstream f(path, std::ios::binary);
  f << text;
  f.close();
  if (!f) return Status::error("cannot write " + path);
  return Status::ok();
}

std::string num(double v, int dp) {
  if (std::isnan(v)) return "-";
  return fmt::format("{:.{}f}", v, dp);
}

std::string mean_pm(const SeedStat& s, double scale) {
  if (s.n == 0 || std::isnan(s.mean)) return "-";
  return num(s.mean * scale) + " ± " + num(s.std * scale);
}

std::string bar_chart(const BarChart& c) {
  const int bar = 14, gap = 10, left = 170, width = 420;
  const int n_series = static_cast<int>(c.series.size());
  int group_h = bar * n_series + gap;
  int h = 30 + group_h * int(c.groups.size()) + 20 * n_series;
  std::string s = fmt::format(
      "<svg id=\"{}\" xmlns=\"http://www.w3.org/2000/svg\" viewBox=\"0 0 {} {}\" "
      "width=\"{}\" height=\"{}\" role=\"img\" aria-label=\"{}\">",
      html_escape(c.id), left + width + 70, h, left + width + 70, h, html_escape(c.aria_label));
  s += fmt::format("<text x=\"{}\" y=\"14\" font-size=\"12\">{}</text>", left, html_escape(c.title));
  int y = 24;
  for (size_t g = 0; g < c.groups.size(); ++g) {
    s += fmt::format("<text x=\"{}\" y=\"{}\" font-size=\"11\" text-anchor=\"end\">{}</text>", left - 6,
                     y + group_h / 2, html_escape(c.groups[g]));
    for (size_t i = 0; i < c.series.size(); ++i) {
      double raw = g < c.values.size() && i < c.values[g].size() ? c.values[g][i] : NAN;
      double v = std::isnan(raw) ? 0 : raw;
      double w = width * std::clamp(v, 0.0, 100.0) / 100.0;
      s += fmt::format(
          "<rect class=\"bar\" x=\"{}\" y=\"{}\" width=\"{:.1f}\" height=\"{}\" fill=\"{}\">"
          "<title>{} / {}: {}</title></rect>",
          left, y, w, bar - 2, kPalette[i % 8], html_escape(c.series[i]), html_escape(c.groups[g]), num(v, 1));
      s += fmt::format("<text x=\"{:.1f}\" y=\"{}\" font-size=\"10\">{}</text>", left + w + 3, y + bar - 4,
                       std::isnan(raw) ? "-" : num(v, 1));
      y += bar;
    }
    y += gap;
  }
  for (size_t i = 0; i < c.series.size(); ++i) {
    s += fmt::format(
        "<rect x=\"{}\" y=\"{}\" width=\"10\" height=\"10\" fill=\"{}\"/>"
        "<text x=\"{}\" y=\"{}\" font-size=\"11\">{}</text>",
        left, y + 2, kPalette[i % 8], left + 14, y + 11, html_escape(c.series[i]));
    y += 20;
  }
  return s + "</svg>";
}

const nlohmann::json* PaperFile::table(const std::string& key) const {
  if (!j.is_object() || !j.contains(key) || !j[key].is_object() || !j[key].contains("rows") ||
      !j[key]["rows"].is_array())
    return nullptr;
  return &j[key];
}

PaperFile read_paper_file(const std::string& path) {
  PaperFile p;
  std::ifstream f(path);
  if (!f) {
    p.note = "reference rows unavailable (no " + path + ")";
    return p;
  }
  try {
    p.j = nlohmann::json::parse(f);
    if (!p.j.is_object()) {
      p.note = "reference rows unavailable (unexpected layout of " + path + ")";
      p.j = nullptr;
    }
  } catch (const std::exception&) {
    p.note = "reference rows unavailable (" + path + " is not JSON)";
    p.j = nullptr;
  }
  return p;
}

}  // namespace cvla::web
