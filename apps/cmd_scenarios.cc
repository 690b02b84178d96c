// criticvla scenarios: the suites, their routes, one route's parameters and picture, and the
// generator of the suite files.
//
//   scenarios suites
//   scenarios list   --suite S [--json]        index, type, abilities, length, weather (a stable table)
//   scenarios show   --suite S --route N [--json]
//   scenarios render --suite S --route N --out FILE.png [--seed K]   bird's-eye view at the trigger
//   scenarios generate --suite NAME --out FILE [--seed K]            write a suite file
//
// `list --json` prints {"suite", "size", "routes": [{"index", "type", "variant", "abilities",
// "length", "weather", "weather_label", "seed", "name", "description", "expect" (smoke only),
// "base_index" (selections only), "error" (only when the route cannot be built)}]}; "length" is the route length
// in metres (the drawn `length` parameter, else the route's geometry), "abilities" the
// Bench2Drive abilities the type counts for.
#include <fmt/format.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>

#include "apps/commands.h"
#include "results/abilities.h"
#include "scenarios/catalog.h"
#include "scenarios/suite.h"
#include "scenarios/suite_file.h"
#include "scenarios/weather.h"
#include "sim/sensors.h"
#include "worker/route_job.h"

namespace cvla::app {

namespace {

std::vector<std::string> ability_names(const std::string& type) {
  std::vector<std::string> out;
  for (Ability a : abilities_of(type)) out.push_back(ability_name(a));
  return out;
}

// Route length without building the network: the drawn parameter, else the route edges' geometry.
double approx_length(const RouteDefinition& d, const SuiteRoute* r) {
  if (r) {
    auto it = r->num.find("length");
    if (it != r->num.end()) return it->second;
  }
  double len = 0;
  const auto& n = d.setup.network;
  for (const auto& id : d.setup.route_edges) {
    const EdgeSpec* e = n.edge(id);
    if (!e) continue;
    std::vector<Vec2> pts;
    for (const auto& nd : n.nodes)
      if (nd.id == e->from) pts.push_back(nd.p);
    for (const auto& p : e->shape) pts.push_back(p);
    for (const auto& nd : n.nodes)
      if (nd.id == e->to) pts.push_back(nd.p);
    len += Polyline(pts).length();
  }
  return std::max(0.0, len - d.setup.start_s - d.setup.end_margin);
}

struct RouteRow {
  int index = 0;
  std::string type, name, weather_label, description, expect;
  int variant = 0, weather = 0, base_index = -1;
  uint64_t seed = 0;
  double length = 0;
  std::vector<std::string> abilities;
  std::string error;
};

Result<std::vector<RouteRow>> rows_of(const std::string& suite) {
  std::vector<RouteRow> rows;
  int n = -1;
  for (const auto& s : list_suites())
    if (s.name == suite) n = s.size;
  if (n < 0) return Status::error(fmt::format("unknown suite '{}'", suite));
  const SuiteFile* file = nullptr;
  if (suite != "smoke") {
    auto f = cached_suite(suite);
    if (!f) return f.status();
    file = *f;
  }
  for (int i = 0; i < n; ++i) {
    RouteRow row;
    row.index = i;
    const SuiteRoute* sr = file ? &file->routes[i] : nullptr;
    auto def = make_route(suite, i, 0);
    if (sr) {
      row.type = sr->type;
      row.variant = sr->variant;
      row.seed = sr->seed;
      row.weather = sr->weather;
      row.base_index = sr->base_index;
      auto w = weather_preset(sr->weather);
      row.weather_label = w ? weather_label(*w) : "?";
    }
    if (def) {
      row.type = def->meta.scenario_type;
      row.name = def->meta.scenario_name;
      row.description = def->description;
      row.expect = def->expect;
      row.length = approx_length(*def, sr);
      if (!sr) {
        row.weather = def->setup.weather.preset;
        row.weather_label = weather_label(def->setup.weather);
      }
    } else {
      row.error = def.message();
      if (sr) {
        auto it = sr->num.find("length");
        if (it != sr->num.end()) row.length = it->second;
      }
    }
    row.abilities = ability_names(row.type);
    rows.push_back(row);
  }
  return rows;
}

std::string join(const std::vector<std::string>& v, const char* sep) {
  std::string o;
  for (const auto& x : v) o += (o.empty() ? "" : sep) + x;
  return o;
}

}  // namespace

void add_scenario_commands(CLI::App& app) {
  auto* sc = app.add_subcommand("scenarios", "Inspect suites and their routes; generate suite files");
  sc->require_subcommand(1);
  sc->add_subcommand("suites", "List the suites")->callback([] {
    for (const auto& s : list_suites()) std::cout << fmt::format("{:<10} {:>4} routes  {}\n", s.name, s.size, s.description);
  });

  // ---- list
  {
    auto* list = sc->add_subcommand("list", "List a suite's routes: index, type, abilities, length, weather");
    struct O {
      std::string suite;
      bool json = false;
    };
    auto o = std::make_shared<O>();
    list->add_option("--suite", o->suite, "Suite name")->required();
    list->add_flag("--json", o->json, "One JSON document (a stable interface for scripts)");
    list->callback([o] {
      auto rows = rows_of(o->suite);
      if (!rows) return fail(kExitBadInput, rows.message());
      if (o->json) {
        nlohmann::ordered_json j;
        j["suite"] = o->suite;
        j["size"] = rows->size();
        j["routes"] = nlohmann::ordered_json::array();
        for (const auto& r : *rows) {
          nlohmann::ordered_json e;
          e["index"] = r.index;
          e["type"] = r.type;
          e["variant"] = r.variant;
          e["abilities"] = r.abilities;
          e["length"] = std::round(r.length * 10) / 10;
          e["weather"] = r.weather;
          e["weather_label"] = r.weather_label;
          e["seed"] = r.seed;
          e["name"] = r.name;
          e["description"] = r.description;
          if (o->suite == "smoke") e["expect"] = r.expect;
          if (r.base_index >= 0) e["base_index"] = r.base_index;
          if (!r.error.empty()) e["error"] = r.error;
          j["routes"].push_back(e);
        }
        std::cout << j.dump(2) << std::endl;
        return;
      }
      if (o->suite == "smoke") {  // the smoke suite's purpose: what each route must show
        for (const auto& r : *rows)
          std::cout << fmt::format("{:>4}  {:<34} W{:<3} expect={:<36} {}\n", r.index, r.name, r.weather,
                                   r.expect.empty() ? "-" : r.expect, r.description);
        return;
      }
      std::cout << fmt::format("{:>5}  {:<42} {:<32} {:>7}  {}\n", "index", "type", "abilities", "length", "weather");
      for (const auto& r : *rows) {
        std::string type = r.base_index >= 0 ? fmt::format("{} (b2d220 {})", r.type, r.base_index) : r.type;
        std::cout << fmt::format("{:>5}  {:<42} {:<32} {:>6.0f}m  W{} {}{}\n", r.index, type,
                                 r.abilities.empty() ? "-" : join(r.abilities, ","), r.length, r.weather,
                                 r.weather_label, r.error.empty() ? "" : "  [" + r.error + "]");
      }
    });
  }

  // ---- show
  {
    auto* show = sc->add_subcommand("show", "Show one route: type, seed, weather, parameters, layout");
    struct O {
      std::string suite;
      int route = 0;
      bool json = false;
    };
    auto o = std::make_shared<O>();
    show->add_option("--suite", o->suite, "Suite name")->required();
    show->add_option("--route", o->route, "Route index")->required();
    show->add_flag("--json", o->json, "As JSON");
    show->callback([o] {
      auto def = make_route(o->suite, o->route, 0);
      const SuiteRoute* sr = nullptr;
      if (o->suite != "smoke") {
        auto f = cached_suite(o->suite);
        if (!f) return fail(kExitBadInput, f.message());
        if (o->route < 0 || o->route >= static_cast<int>((*f)->routes.size()))
          return fail(kExitBadInput, fmt::format("route {} is not in suite '{}'", o->route, o->suite));
        sr = &(*f)->routes[o->route];
      } else if (!def) {
        return fail(kExitBadInput, def.message());
      }
      nlohmann::ordered_json j;
      j["suite"] = o->suite;
      j["index"] = o->route;
      j["type"] = sr ? sr->type : def->meta.scenario_type;
      if (sr) {
        if (sr->base_index >= 0) j["base_index"] = sr->base_index;
        j["variant"] = sr->variant;
        j["seed"] = sr->seed;
        j["weather"] = sr->weather;
        if (auto w = weather_preset(sr->weather)) {
          j["weather_label"] = weather_label(*w);
          j["weather_values"] = {{"cloudiness", w->cloudiness}, {"precipitation", w->precipitation},
                                 {"puddles", w->puddles},       {"wetness", w->wetness},
                                 {"wind", w->wind},             {"sun_altitude", w->sun_altitude},
                                 {"fog_density", w->fog_density}};
        }
      }
      const ScenarioType* t = find_scenario_type(j["type"].get<std::string>());
      nlohmann::ordered_json params = nlohmann::ordered_json::array();
      if (sr) {
        auto spec_of = [&](const std::string& k) -> const ParamSpec* {
          if (!t) return nullptr;
          for (const auto& p : t->params)
            if (p.name == k) return &p;
          return nullptr;
        };
        for (const auto& [k, v] : sr->num) {
          nlohmann::ordered_json e{{"name", k}, {"value", v}};
          if (const ParamSpec* s = spec_of(k)) e["range"] = {s->lo, s->hi}, e["doc"] = s->doc;
          params.push_back(e);
        }
        for (const auto& [k, v] : sr->str) {
          nlohmann::ordered_json e{{"name", k}, {"value", v}};
          if (const ParamSpec* s = spec_of(k)) e["choices"] = s->choices, e["doc"] = s->doc;
          params.push_back(e);
        }
      }
      j["params"] = params;
      j["abilities"] = ability_names(j["type"].get<std::string>());
      if (t) j["template"] = t->template_name, j["family"] = t->family;
      if (def) {
        j["name"] = def->meta.scenario_name;
        j["description"] = def->description;
        j["route_edges"] = def->setup.route_edges;
        j["length"] = std::round(approx_length(*def, sr) * 10) / 10;
        j["props"] = def->setup.props.size();
        j["scripted_actors"] = def->setup.scripted.size();
      } else {
        j["error"] = def.message();
      }
      if (o->json) {
        std::cout << j.dump(2) << std::endl;
        return;
      }
      std::cout << fmt::format("{} route {}: {}{}\n", o->suite, o->route, j["type"].get<std::string>(),
                               sr && sr->base_index >= 0 ? fmt::format(" (b2d220 route {})", sr->base_index) : "");
      if (def) std::cout << "  " << def->description << "\n";
      else std::cout << "  (cannot build: " << def.message() << ")\n";
      if (t) std::cout << fmt::format("  family {}, template {}\n", t->family, t->template_name);
      std::cout << "  abilities: " << (j["abilities"].empty() ? "-" : join(ability_names(j["type"]), ", ")) << "\n";
      if (sr) {
        std::cout << fmt::format("  variant {}  seed {}  weather W{} ({})\n", sr->variant, sr->seed, sr->weather,
                                 j.value("weather_label", "?"));
        std::cout << "  parameters:\n";
        for (const auto& p : params) {
          std::string v = p["value"].is_string() ? p["value"].get<std::string>() : fmt::format("{}", p["value"].get<double>());
          std::string range = p.contains("range") ? fmt::format("[{}, {}]", p["range"][0].get<double>(), p["range"][1].get<double>())
                                                  : (p.contains("choices") ? "{" + join(p["choices"].get<std::vector<std::string>>(), ", ") + "}" : "");
          std::cout << fmt::format("    {:<24} {:<28} {:<16} {}\n", p["name"].get<std::string>(), v, range, p.value("doc", ""));
        }
      }
      if (def)
        std::cout << fmt::format("  route ~{:.0f} m on edges {}; {} props, {} scripted actors\n", j["length"].get<double>(),
                                 join(def->setup.route_edges, " "), def->setup.props.size(), def->setup.scripted.size());
    });
  }

  // ---- render
  {
    auto* render = sc->add_subcommand("render", "Render a route's bird's-eye view at its trigger moment to PNG");
    struct O {
      std::string suite, out;
      int route = 0;
      uint64_t seed = 0;
    };
    auto o = std::make_shared<O>();
    render->add_option("--suite", o->suite, "Suite name")->required();
    render->add_option("--route", o->route, "Route index")->required();
    render->add_option("--out", o->out, "PNG file to write")->required();
    render->add_option("--seed", o->seed, "Run seed (traffic)");
    render->callback([o] {
      auto def = make_route(o->suite, o->route, o->seed);
      if (!def) return fail(kExitBadInput, def.message());
      double trigger = 0;
      if (o->suite != "smoke")
        if (auto f = cached_suite(o->suite); f && o->route < static_cast<int>((*f)->routes.size())) {
          const auto& num = (*f)->routes[o->route].num;
          auto it = num.find("trigger");
          if (it != num.end()) trigger = it->second;
        }
      // Drive the route with `cruise` up to the trigger (at most a minute), then draw.
      SensorConfig cfg;
      cfg.bev_size = 512;
      cfg.bev_ppm = 5;
      cfg.bev_range = 80;
      auto renderer = std::make_shared<SensorRenderer>(cfg);
      auto img = std::make_shared<Image>();
      auto done = std::make_shared<bool>(false);
      RouteJob job;
      job.suite = o->suite;
      job.route = o->route;
      job.seed = o->seed;
      job.settings = {{"sim.camera", "off"}, {"sim.max_ticks", "1200"}};
      auto rec = run_route_job(job, [=](const World& w, const SensorFrame&, const AgentOutput*) {
        if (*done) return;
        const auto& route = w.route();
        Polyline line = route.polyline();
        double s = line.project(w.ego().position).s;
        bool last = w.tick() >= 1199;
        if (s >= trigger || last) {
          renderer->set_map(&w.lanes());
          renderer->render_bev(w.snapshot(false), img.get());
          *done = true;
        }
      });
      if (!rec) return fail(kExitBadInput, rec.message());
      if (img->empty()) return fail(kExitFailed, "the route ended before anything was drawn");
      Status st = SensorRenderer::write_png(*img, o->out);
      if (!st) return fail(kExitFailed, st.message());
      std::cout << fmt::format("{} route {} ({}): bird's-eye view at route metre {:.1f} -> {}\n", o->suite, o->route,
                               def->meta.scenario_type, trigger, o->out);
    });
  }

  // ---- generate
  {
    auto* gen = sc->add_subcommand("generate", "Draw a suite file (deterministic: the same seed gives the same file)");
    struct O {
      std::string suite, out;
      uint64_t seed = 0;
    };
    auto o = std::make_shared<O>();
    gen->add_option("--suite", o->suite, "b2d220, core44 or train")->required();
    gen->add_option("--out", o->out, "File to write (e.g. scenarios/data/b2d220.toml)")->required();
    gen->add_option("--seed", o->seed, "Generator seed (default: the suite's own)");
    gen->callback([o] {
      auto s = generate_suite(o->suite, o->seed);
      if (!s) return fail(kExitBadInput, s.message());
      std::string text = suite_file_text(*s);
      // The text must load back: a check against the ranges before anything is written.
      if (s->base.empty()) {
        auto back = parse_suite_text(text, o->out);
        if (!back) return fail(kExitFailed, back.message());
      }
      std::string tmp = o->out + ".tmp";
      {
        std::ofstream f(tmp, std::ios::trunc);
        f << text;
        if (!f) return fail(kExitFailed, fmt::format("--out {}: cannot write", o->out));
      }
      if (std::rename(tmp.c_str(), o->out.c_str()) != 0) return fail(kExitFailed, fmt::format("--out {}: cannot write", o->out));
      std::cout << fmt::format("suite {}: {} routes -> {}\n", s->suite, s->base.empty() ? s->routes.size() : s->indices.size(),
                               o->out);
    });
  }
}

}  // namespace cvla::app
