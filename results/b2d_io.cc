#include "results/b2d_io.h"

#include <fmt/format.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>

#include "core/hash.h"
#include "core/pyround.h"

namespace cvla {

namespace {

using oj = nlohmann::ordered_json;

const char* kTopKeys[] = {"route_id", "scenario_name",   "weather_id",  "save_name",
                          "status",   "num_infractions", "infractions", "scores",
                          "meta",     "town_name"};
const char* kScoreKeys[] = {"score_route", "score_penalty", "score_composed"};
const char* kMetaKeys[] = {"route_length", "duration_game", "duration_system"};

// Copies `src`'s members into `dst`: first those named in `order`, then the rest.
template <size_t N>
oj ordered_object(const nlohmann::json& src, const char* const (&order)[N]) {
  oj out = oj::object();
  for (const char* k : order)
    if (auto it = src.find(k); it != src.end()) out[k] = oj(*it);
  for (auto it = src.begin(); it != src.end(); ++it)
    if (std::find_if(std::begin(order), std::end(order),
                     [&](const char* k) { return it.key() == k; }) == std::end(order))
      out[it.key()] = oj(it.value());
  return out;
}

}  // namespace

oj b2d_ordered_record(const nlohmann::json& r, std::optional<int> index, bool keep_extras) {
  oj out = oj::object();
  if (index) out["index"] = *index;
  for (const char* k : kTopKeys) {
    auto it = r.find(k);
    if (it == r.end()) continue;
    if (std::string(k) == "infractions" && it->is_object()) {
      oj inf = oj::object();
      for (const char* key : kB2dInfractionKeys)
        if (auto l = it->find(key); l != it->end()) inf[key] = oj(*l);
      out[k] = std::move(inf);
    } else if (std::string(k) == "scores" && it->is_object()) {
      out[k] = ordered_object(*it, kScoreKeys);
    } else if (std::string(k) == "meta" && it->is_object()) {
      out[k] = ordered_object(*it, kMetaKeys);
    } else {
      out[k] = oj(*it);
    }
  }
  if (keep_extras)
    for (auto it = r.begin(); it != r.end(); ++it) {
      if (it.key() == "index") continue;
      if (std::find_if(std::begin(kTopKeys), std::end(kTopKeys),
                       [&](const char* k) { return it.key() == k; }) != std::end(kTopKeys))
        continue;
      out[it.key()] = oj(it.value());
    }
  return out;
}

Result<oj> b2d_merged(const std::vector<nlohmann::json>& records, bool keep_extras) {
  std::vector<RouteFigures> figs;
  std::vector<std::pair<std::string, const nlohmann::json*>> order;
  for (const auto& r : records) {
    auto f = route_figures(r);
    if (!f) return f.status();
    order.emplace_back(f->route_id, &r);
    figs.push_back(std::move(*f));
  }
  // merge_route_json.py: sorted(records, key=route_id, reverse=True); Python's sort is stable.
  std::stable_sort(order.begin(), order.end(),
                   [](const auto& a, const auto& b) { return a.first > b.first; });
  oj recs = oj::array();
  for (const auto& [id, r] : order)
    recs.push_back(b2d_ordered_record(*r, std::nullopt, keep_extras));
  B2dLiteral lit = b2d_literal(figs);
  oj j;
  j["_checkpoint"] = {{"records", std::move(recs)}};
  j["driving score"] = lit.driving_score;
  j["success rate"] = lit.success_rate;
  j["eval num"] = lit.eval_num;
  return j;
}

oj b2d_global_record(const std::vector<RouteFigures>& results, int planned) {
  RunScore s = score_run(results, {});
  int n = static_cast<int>(results.size());
  bool any_failed = false, any_completed = false;
  for (const auto& r : results) {
    any_failed |= r.status.rfind("Failed", 0) == 0;
    any_completed |= r.status == "Completed";
  }
  oj g;
  g["index"] = -1;
  g["route_id"] = -1;
  g["status"] = any_failed ? "Failed" : any_completed ? "Completed" : "Perfect";
  oj inf = oj::object();
  for (int k = 0; k < kB2dInfractionKinds; ++k)
    inf[kB2dInfractionKeys[k]] = py_round(s.per_km[k], 3);
  g["infractions"] = inf;
  auto field = [](const RouteFigures& r, int which) {
    return which == 0 ? r.score : which == 1 ? r.route_completion : r.penalty;
  };
  const char* keys[] = {"score_composed", "score_route", "score_penalty"};
  oj mean = oj::object(), sd = oj::object();
  for (int w = 0; w < 3; ++w) {
    double sum = 0;
    for (const auto& r : results) sum += field(r, w);
    double m = planned > 0 ? sum / planned : 0;
    mean[keys[w]] = py_round(m, 3);
    double ss = 0;
    if (n > 1) {
      double avg = sum / n;
      for (const auto& r : results) ss += (field(r, w) - avg) * (field(r, w) - avg);
      ss = std::sqrt(ss / (n - 1));
    }
    sd[keys[w]] = py_round(ss, 3);
  }
  g["scores_mean"] = mean;
  g["scores_std_dev"] = sd;
  oj exceptions = oj::array();
  for (const auto& r : results)
    if (r.status.rfind("Failed", 0) == 0)
      exceptions.push_back({r.route_id, r.route_index, r.status});
  g["meta"] = {{"total_length", py_round(s.total_length, 3)},
               {"duration_game", py_round(s.duration_game, 3)},
               {"duration_system", py_round(s.duration_system, 3)},
               {"exceptions", exceptions}};
  return g;
}

Result<oj> b2d_checkpoint(const std::vector<StoredResult>& results, int planned, bool keep_extras) {
  // (`planned` is the suite size: the leaderboard's progress total and global-record divisor.)
  std::vector<RouteFigures> figs;
  std::vector<const StoredResult*> order;
  for (const auto& r : results) {
    auto f = route_figures(r.record);
    if (!f) return f.status();
    figs.push_back(std::move(*f));
    order.push_back(&r);
  }
  std::stable_sort(order.begin(), order.end(), [](const StoredResult* a, const StoredResult* b) {
    return a->route_index < b->route_index;
  });
  oj recs = oj::array();
  for (const StoredResult* r : order) {
    auto own = r->record.find("index");  // an imported checkpoint record keeps its position
    int index = own != r->record.end() && own->is_number_integer() ? own->get<int>() : r->route_index;
    recs.push_back(b2d_ordered_record(r->record, index, keep_extras));
  }
  int done = static_cast<int>(results.size());
  bool finished = planned > 0 && done >= planned;
  oj j;
  j["_checkpoint"]["global_record"] = finished ? b2d_global_record(figs, planned) : oj::object();
  j["_checkpoint"]["progress"] = {done, planned};
  j["_checkpoint"]["records"] = std::move(recs);
  j["entry_status"] = finished ? "Finished" : "Started";
  j["eligible"] = finished;
  j["sensors"] = {"carla_camera", "carla_speedometer", "carla_gnss", "carla_imu"};
  oj values = oj::array(), labels = oj::array();
  if (finished) {
    const oj& g = j["_checkpoint"]["global_record"];
    for (const char* k : {"score_composed", "score_route", "score_penalty"})
      values.push_back(py_repr(g["scores_mean"][k].get<double>()));
    for (const char* k :
         {"collisions_pedestrian", "collisions_vehicle", "collisions_layout", "red_light",
          "stop_infraction", "outside_route_lanes", "route_dev", "route_timeout", "vehicle_blocked",
          "yield_emergency_vehicle_infractions", "scenario_timeouts", "min_speed_infractions"})
      values.push_back(py_repr(g["infractions"][k].get<double>()));
    labels = {"Avg. driving score",
              "Avg. route completion",
              "Avg. infraction penalty",
              "Collisions with pedestrians",
              "Collisions with vehicles",
              "Collisions with layout",
              "Red lights infractions",
              "Stop sign infractions",
              "Off-road infractions",
              "Route deviations",
              "Route timeouts",
              "Agent blocked",
              "Yield emergency vehicles infractions",
              "Scenario timeouts",
              "Min speed infractions"};
  }
  j["values"] = values;
  j["labels"] = labels;
  return j;
}

Result<oj> export_b2d(Store& store, int64_t run_id, B2dLayout layout, bool keep_extras) {
  auto run = store.run(run_id);
  if (!run) return run.status();
  auto rs = store.results(run_id);
  if (!rs) return rs.status();
  auto tag = [run_id](const Status& s) {
    return Status::error(fmt::format("run {}: {}", run_id, s.message()));
  };
  if (layout == B2dLayout::Merged) {
    std::vector<nlohmann::json> recs;
    for (const auto& r : *rs) recs.push_back(r.record);
    auto j = b2d_merged(recs, keep_extras);
    if (!j) return tag(j.status());
    return j;
  }
  int size = std::max(static_cast<int>(run->routes.size()), run_suite_size(*run));
  auto j = b2d_checkpoint(*rs, size, keep_extras);
  if (!j) return tag(j.status());
  return j;
}

// ---------------------------------------------------------------------------------------------
// Import

Result<B2dFile> parse_b2d(const nlohmann::json& j, const std::string& name,
                          const B2dReadOptions& opt) {
  auto bad = [&](const std::string& what) { return Status::error(name + ": " + what); };
  if (!j.is_object()) return bad("not a JSON object");
  auto cp = j.find("_checkpoint");
  if (cp == j.end()) return bad("field '_checkpoint' is missing (not a Bench2Drive file)");
  if (!cp->is_object()) return bad("field '_checkpoint' must be an object");
  auto recs = cp->find("records");
  if (recs == cp->end()) return bad("field '_checkpoint.records' is missing");
  if (!recs->is_array()) return bad("field '_checkpoint.records' must be an array");

  B2dFile f;
  bool merged = j.contains("driving score") || j.contains("success rate") || j.contains("eval num");
  bool checkpoint = cp->contains("progress") || j.contains("entry_status");
  if (merged && checkpoint) return bad("has both merged.json and checkpoint fields");
  if (!merged && !checkpoint)
    return bad(
        "neither a merged.json ('driving score', 'success rate', 'eval num') nor a "
        "checkpoint file ('_checkpoint.progress', 'entry_status')");
  if (merged) {
    f.layout = B2dLayout::Merged;
    for (const char* k : {"driving score", "success rate"}) {
      auto it = j.find(k);
      if (it == j.end()) return bad(fmt::format("field '{}' is missing", k));
      if (!it->is_number()) return bad(fmt::format("field '{}' must be a number", k));
      (std::string(k) == "driving score" ? f.driving_score : f.success_rate) = it->get<double>();
    }
    auto en = j.find("eval num");
    if (en == j.end()) return bad("field 'eval num' is missing");
    if (!en->is_number_integer()) return bad("field 'eval num' must be an integer");
    f.eval_num = en->get<int>();
  } else {
    f.layout = B2dLayout::Checkpoint;
    if (auto p = cp->find("progress"); p != cp->end()) {
      if (!p->is_array() || p->size() != 2 || !(*p)[0].is_number_integer() ||
          !(*p)[1].is_number_integer())
        return bad("field '_checkpoint.progress' must be [routes_done, routes_total]");
      f.progress_done = (*p)[0].get<int>();
      f.progress_total = (*p)[1].get<int>();
    }
    if (auto g = cp->find("global_record"); g != cp->end() && !g->is_object())
      return bad("field '_checkpoint.global_record' must be an object");
    if (auto e = j.find("entry_status"); e != j.end()) {
      if (!e->is_string()) return bad("field 'entry_status' must be a string");
      f.entry_status = e->get<std::string>();
      static const std::set<std::string> ok = {"Started", "Finished", "Rejected", "Crashed",
                                               "Invalid"};
      if (!ok.count(f.entry_status))
        return bad("field 'entry_status' is '" + f.entry_status +
                   "', not a Bench2Drive entry status");
    }
    if (auto e = j.find("eligible"); e != j.end() && !e->is_boolean())
      return bad("field 'eligible' must be true or false");
  }
  for (size_t i = 0; i < recs->size(); ++i) {
    const nlohmann::json& r = (*recs)[i];
    std::string where = fmt::format("record {}", i);
    if (f.layout == B2dLayout::Checkpoint) {
      if (!r.is_object()) return bad(where + ": not a JSON object");
      auto idx = r.find("index");
      if (idx == r.end())
        return bad(where + ": field 'index' is missing (checkpoint records have it)");
      if (!idx->is_number_integer()) return bad(where + ": field 'index' must be an integer");
    }
    auto fig = route_figures(r);
    if (!fig) return bad(where + ": " + fig.message());
    f.carla |= !fig->has_criticvla;
    f.records.push_back(r);
    f.figures.push_back(std::move(*fig));
  }
  // One record per route: the store keeps one, and the ability tool would read only the first
  // while the merge tool counts both.
  std::map<int, size_t> first;
  for (size_t i = 0; i < f.figures.size(); ++i) {
    auto [it, fresh] = first.emplace(f.figures[i].route_index, i);
    if (!fresh)
      return bad(fmt::format("record {}: route {} ({}) appears twice (records {} and {})", i,
                             f.figures[i].route_index, f.figures[i].route_id, it->second, i));
  }
  // The suite size: what Bench2Drive divides by for CARLA records, else what our export says.
  if (opt.suite_size > 0)
    f.suite_size = opt.suite_size;
  else if (f.carla)
    f.suite_size = kB2dRouteCount;
  else
    f.suite_size = f.progress_total.value_or(0);
  int routes = static_cast<int>(first.size());
  if (f.suite_size > 0 && f.progress_total && *f.progress_total != f.suite_size)
    return bad(fmt::format(
        "field '_checkpoint.progress' says a suite of {} routes, not {} (records of another "
        "suite size; give --suite-size to import it as such)",
        *f.progress_total, f.suite_size));
  if (f.suite_size > 0 && routes > f.suite_size)
    return bad(fmt::format("{} routes, more than the suite's {} (records of another suite size)",
                           routes, f.suite_size));
  if (f.eval_num && *f.eval_num != static_cast<int>(f.records.size()))
    return bad(fmt::format("field 'eval num' is {}, but the file holds {} records", *f.eval_num,
                           f.records.size()));
  if (f.suite_size <= 0) f.suite_size = routes;
  return f;
}

Result<std::map<int, double>> read_junction_completion(const std::string& path,
                                                       const B2dFile& file) {
  auto bad = [&](const std::string& what) { return Status::error(path + ": " + what); };
  std::ifstream in(path, std::ios::binary);
  if (!in) return bad("cannot read the file");
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(in);
  } catch (const nlohmann::json::exception& e) {
    std::string m = e.what();
    std::replace(m.begin(), m.end(), '\n', ' ');
    return bad("not JSON (" + m + ")");
  }
  if (!j.is_object())
    return bad("not a JSON object (expected route id -> junction completion)");
  std::map<int, const RouteFigures*> routes;
  for (const auto& f : file.figures) routes.emplace(f.route_index, &f);
  std::map<int, double> out;
  for (auto it = j.begin(); it != j.end(); ++it) {
    const std::string& k = it.key();
    int id = -1;
    if (!k.empty() && k.size() < 10 && std::all_of(k.begin(), k.end(), ::isdigit)) id = std::stoi(k);
    if (id < 0) return bad("key '" + k + "' is not a route id (the XML route's id, digits only)");
    if (!routes.count(id)) return bad("route " + k + " is not a route of the imported file");
    if (!it->is_number()) return bad("route " + k + ": the junction completion must be a number");
    double v = it->get<double>();
    if (!(v >= 0 && v <= 1))
      return bad("route " + k + ": junction completion " + py_repr(v) + " is outside [0, 1]");
    out[id] = v;
  }
  // Traffic_Signs must then be exact: every credit it decides needs its value.
  int needed = 0;
  std::string first_needed;
  for (const auto& [id, f] : routes) {
    bool ts = false;
    for (Ability a : abilities_of(f->scenario_type)) ts |= a == Ability::TrafficSigns;
    RouteFigures g = *f;
    if (out.count(id)) g.junction_completion = out[id];
    if (ts && !g.success && !traffic_signs_decidable(g) && needed++ == 0) first_needed = f->route_id;
  }
  if (needed)
    return bad(fmt::format("no junction completion for {} failed Traffic_Signs route(s) without a red "
                           "light or stop entry, first {}",
                           needed, first_needed));
  return out;
}

Result<B2dFile> read_b2d_file(const std::string& path, const B2dReadOptions& opt) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return Status::error(path + ": cannot read the file");
  std::stringstream ss;
  ss << in.rdbuf();
  if (in.bad()) return Status::error(path + ": cannot read the file");
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(ss.str());
  } catch (const nlohmann::json::exception& e) {
    std::string m = e.what();
    std::replace(m.begin(), m.end(), '\n', ' ');
    return Status::error(path + ": not JSON (" + m + ")");
  }
  return parse_b2d(j, path, opt);
}

Result<B2dImportReport> import_b2d(Store& store, const std::string& path,
                                   const B2dImportOptions& opt) {
  auto file = read_b2d_file(path);
  if (!file) return file.status();
  return import_b2d(store, *file, path, opt);
}

Result<B2dImportReport> import_b2d(Store& store, const B2dFile& f, const std::string& path,
                                   const B2dImportOptions& opt) {
  const B2dFile* file = &f;
  namespace fs = std::filesystem;
  B2dImportReport rep;
  rep.layout = file->layout;
  rep.records = static_cast<int>(file->records.size());
  rep.literal = b2d_literal(file->figures);
  rep.declared_driving_score = file->driving_score;
  rep.declared_success_rate = file->success_rate;
  rep.declared_total = file->progress_total;
  rep.suite_size = file->suite_size;
  rep.campaign = opt.campaign.empty() ? fs::path(path).filename().string() : opt.campaign;
  std::string variant = opt.variant.empty() ? fs::path(path).stem().string() : opt.variant;

  // The routes (one record each: parse_b2d refused repeats).
  std::vector<int> routes;
  std::string suite;
  for (size_t i = 0; i < file->records.size(); ++i) {
    routes.push_back(file->figures[i].route_index);
    const auto& r = file->records[i];
    if (auto c = r.find("criticvla"); c != r.end() && c->is_object()) {
      auto s = c->find("suite");
      if (s != c->end() && s->is_string()) {
        if (suite.empty())
          suite = s->get<std::string>();
        else if (suite != s->get<std::string>())
          suite = "mixed";
      }
    }
  }
  std::sort(routes.begin(), routes.end());

  auto found = store.find_campaign(rep.campaign);
  if (!found) return found.status();
  if (*found) {
    rep.campaign_id = (*found)->id;
  } else {
    CampaignInfo c;
    c.name = rep.campaign;
    c.spec_text = "";
    c.code_version = "";
    c.host = "";
    c.tags = {"import"};
    auto id = store.create_campaign(c);
    if (!id) return id.status();
    rep.campaign_id = *id;
    rep.campaign_created = true;
  }
  RunInfo run;
  run.campaign_id = rep.campaign_id;
  run.variant = variant;
  nlohmann::json cfg = {{"source_file", path},
                        {"layout", file->layout == B2dLayout::Merged ? "merged" : "checkpoint"},
                        {"records", rep.records}};
  if (file->driving_score) cfg["declared_driving_score"] = *file->driving_score;
  if (file->success_rate) cfg["declared_success_rate"] = *file->success_rate;
  if (file->eval_num) cfg["declared_eval_num"] = *file->eval_num;
  if (file->progress_total)
    cfg["declared_progress"] = {*file->progress_done, *file->progress_total};
  if (!file->entry_status.empty()) cfg["entry_status"] = file->entry_status;
  cfg["suite_size"] = file->suite_size;
  for (const auto& [id, jc] : opt.junction_completion)  // validated by read_junction_completion()
    cfg["junction_completion"][std::to_string(id)] = jc;
  run.variant_config = cfg;
  std::string content;
  for (const auto& r : file->records) content += r.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace) + "\n";
  run.config_hash = hex64(fnv1a64(content));  // of the records, as parsed
  run.seed = opt.seed;
  run.suite = suite.empty() ? "b2d" : suite;
  run.routes = routes;
  run.source = "import:" + path;
  auto rid = store.add_run(run);
  if (!rid) return rid.status();
  rep.run_id = *rid;
  std::vector<ResultPut> batch;
  for (size_t i = 0; i < file->records.size(); ++i)
    batch.push_back({file->figures[i].route_index, file->records[i], file->figures[i].attempt});
  auto ok = store.put_results(rep.run_id, batch);  // one transaction
  if (!ok) return ok.status();
  for (bool stored : *ok) rep.stored += stored;
  auto scored = score_stored_run(store, rep.run_id);
  if (!scored) return scored.status();
  rep.score = scored->score;
  return rep;
}

}  // namespace cvla
