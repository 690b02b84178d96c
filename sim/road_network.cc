#include "sim/road_network.h"

#include <fmt/format.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

#include "core/hash.h"

namespace cvla {
namespace fs = std::filesystem;

namespace {

// Options that shape the compiled network; part of the cache key.
// --internal-junctions.vehicle-width: where a car turning across others waits inside a junction
// is computed for a car of this width on the crossing lane. At SUMO's 1.8 m a left turner waited
// with its nose 0.85 m from the centre of a crossing turn, in the way of our 1.86 m ego on it
// (which waits for the nose while SUMO holds the car for the ego); 2.6 m leaves room to pass.
std::vector<std::string> netconvert_options(const NetworkSpec& s) {
  std::vector<std::string> o = {
      "--offset.disable-normalization", "true", "--no-turnarounds", "true",
      "--junctions.corner-detail",      "5",    "--tls.default-type", "static",
      "--tls.green.time",               fmt::format("{:.0f}", s.tls_green),
      "--tls.yellow.time",              fmt::format("{:.0f}", s.tls_yellow),
      "--walkingareas",                 s.crossings ? "true" : "false",
      "--crossings.guess",              s.crossings ? "true" : "false",
      "--sidewalks.guess",              "false",  "--no-warnings", "true",
      "--internal-junctions.vehicle-width", "2.6"};
  return o;
}

std::string xml_point_list(const std::vector<Vec2>& pts) {
  std::string out;
  for (size_t i = 0; i < pts.size(); ++i)
    out += fmt::format("{}{:.3f},{:.3f}", i ? " " : "", pts[i].x(), pts[i].y());
  return out;
}

bool valid_id(const std::string& id) {
  if (id.empty() || id.size() > 64) return false;
  for (char c : id)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-' || c == '.')) return false;
  return true;
}

}  // namespace

const EdgeSpec* NetworkSpec::edge(const std::string& id) const {
  for (const auto& e : edges)
    if (e.id == id) return &e;
  return nullptr;
}

int NetworkSpec::first_driving_lane(const std::string& edge_id) const {
  const EdgeSpec* e = edge(edge_id);
  if (!e) return -1;
  return (e->sidewalk_width > 0) + (e->parking_width > 0) + (e->bike_width > 0);
}

std::string NetworkSpec::nodes_xml() const {
  std::string x = "<nodes>\n";
  for (const auto& n : nodes)
    x += fmt::format("  <node id=\"{}\" x=\"{:.3f}\" y=\"{:.3f}\" type=\"{}\"/>\n", n.id, n.p.x(),
                     n.p.y(), n.type);
  return x + "</nodes>\n";
}

std::string NetworkSpec::edges_xml() const {
  std::string x = "<edges>\n";
  for (const auto& e : edges) {
    int n = (e.sidewalk_width > 0) + (e.parking_width > 0) + (e.bike_width > 0) + e.driving_lanes;
    x += fmt::format("  <edge id=\"{}\" from=\"{}\" to=\"{}\" priority=\"{}\" numLanes=\"{}\" speed=\"{:.3f}\"",
                     e.id, e.from, e.to, e.priority, n, e.speed);
    if (!e.shape.empty()) x += fmt::format(" shape=\"{}\"", xml_point_list(e.shape));
    x += ">\n";
    int idx = 0;
    if (e.sidewalk_width > 0)
      x += fmt::format("    <lane index=\"{}\" allow=\"pedestrian\" width=\"{:.2f}\"/>\n", idx++, e.sidewalk_width);
    if (e.parking_width > 0)  // parked cars are props; SUMO traffic never uses this lane
      x += fmt::format("    <lane index=\"{}\" allow=\"custom1\" width=\"{:.2f}\"/>\n", idx++, e.parking_width);
    if (e.bike_width > 0)
      x += fmt::format("    <lane index=\"{}\" allow=\"bicycle\" width=\"{:.2f}\"/>\n", idx++, e.bike_width);
    for (int i = 0; i < e.driving_lanes; ++i)
      x += fmt::format("    <lane index=\"{}\" disallow=\"pedestrian custom1\" width=\"{:.2f}\"/>\n", idx++,
                       e.lane_width);
    x += "  </edge>\n";
  }
  return x + "</edges>\n";
}

std::string NetworkSpec::connections_xml() const {
  std::string x = "<connections>\n";
  for (const auto& c : connections) {
    x += fmt::format("  <connection from=\"{}\" to=\"{}\"", c.from, c.to);
    if (c.from_lane >= 0) x += fmt::format(" fromLane=\"{}\"", c.from_lane);
    if (c.to_lane >= 0) x += fmt::format(" toLane=\"{}\"", c.to_lane);
    x += "/>\n";
  }
  return x + "</connections>\n";
}

uint64_t NetworkSpec::content_hash() const {
  uint64_t h = fnv1a64(nodes_xml());
  h = fnv1a64(edges_xml(), h);
  h = fnv1a64(connections_xml(), h);
  for (const auto& o : netconvert_options(*this)) h = fnv1a64(o + "\n", h);
  return h;
}

Status validate(const NetworkSpec& s) {
  std::set<std::string> nodes, edges;
  if (s.nodes.size() < 2) return Status::error("network: needs at least 2 nodes");
  if (s.edges.empty()) return Status::error("network: needs at least 1 edge");
  for (const auto& n : s.nodes) {
    if (!valid_id(n.id)) return Status::error(fmt::format("network: bad node id '{}'", n.id));
    if (!nodes.insert(n.id).second) return Status::error(fmt::format("network: duplicate node '{}'", n.id));
    if (!std::isfinite(n.p.x()) || !std::isfinite(n.p.y()))
      return Status::error(fmt::format("network: node '{}' has a non-finite position", n.id));
    static const std::set<std::string> types = {"priority", "traffic_light", "priority_stop", "allway_stop",
                                                "right_before_left", "dead_end"};
    if (!types.count(n.type)) return Status::error(fmt::format("network: node '{}' has unknown type '{}'", n.id, n.type));
  }
  for (const auto& e : s.edges) {
    if (!valid_id(e.id)) return Status::error(fmt::format("network: bad edge id '{}'", e.id));
    if (!edges.insert(e.id).second) return Status::error(fmt::format("network: duplicate edge '{}'", e.id));
    if (!nodes.count(e.from) || !nodes.count(e.to))
      return Status::error(fmt::format("network: edge '{}' references an unknown node", e.id));
    if (e.from == e.to) return Status::error(fmt::format("network: edge '{}' is a loop", e.id));
    if (e.driving_lanes < 1 || e.driving_lanes > 6)
      return Status::error(fmt::format("network: edge '{}' needs 1-6 driving lanes", e.id));
    if (!(e.speed > 0 && e.speed < 70)) return Status::error(fmt::format("network: edge '{}' speed out of range", e.id));
    if (!(e.lane_width >= 2.0 && e.lane_width <= 6.0))
      return Status::error(fmt::format("network: edge '{}' lane width out of range", e.id));
  }
  for (const auto& c : s.connections)
    if (!edges.count(c.from) || !edges.count(c.to))
      return Status::error(fmt::format("network: connection {}->{} references an unknown edge", c.from, c.to));
  return Status::ok();
}

std::string default_cache_dir() {
  if (const char* c = std::getenv("CRITICVLA_CACHE"); c && *c) return c;
  if (const char* h = std::getenv("HOME"); h && *h) return std::string(h) + "/.cache/criticvla";
  return "/tmp/criticvla-cache";
}

namespace {

bool write_file(const fs::path& p, const std::string& text) {
  std::ofstream f(p, std::ios::binary | std::ios::trunc);
  f << text;
  return static_cast<bool>(f);
}

// Runs a program with arguments, stdout+stderr to `log`; returns its exit status.
int run_program(const std::vector<std::string>& argv, const fs::path& log) {
  pid_t pid = fork();
  if (pid < 0) return -1;
  if (pid == 0) {
    FILE* f = std::freopen(log.c_str(), "w", stdout);
    if (f) dup2(fileno(stdout), 2);
    if (!std::getenv("SUMO_HOME")) setenv("SUMO_HOME", "/usr/share/sumo", 1);
    std::vector<char*> args;
    for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
    args.push_back(nullptr);
    execvp(args[0], args.data());
    _exit(127);
  }
  int st = 0;
  if (waitpid(pid, &st, 0) < 0) return -1;
  return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

std::string first_error_line(const fs::path& log) {
  std::ifstream f(log);
  std::string line, first;
  while (std::getline(f, line)) {
    if (line.find("Error") != std::string::npos) return line;
    if (first.empty() && !line.empty()) first = line;
  }
  return first.empty() ? "no output" : first;
}

}  // namespace

Result<std::string> build_network(const NetworkSpec& spec, const std::string& cache_dir) {
  if (Status st = validate(spec); !st) return st;
  fs::path dir = fs::path(cache_dir) / ("net-" + hex64(spec.content_hash()));
  fs::path net = dir / "net.net.xml";
  std::error_code ec;
  if (fs::exists(net, ec)) return net.string();
  fs::create_directories(dir, ec);
  if (ec) return Status::error(fmt::format("network cache: cannot create {}: {}", dir.string(), ec.message()));
  // Unique names per process so concurrent builders never share a half-written file.
  std::string tag = fmt::format(".{}", getpid());
  fs::path nod = dir / ("net.nod.xml" + tag), edg = dir / ("net.edg.xml" + tag),
           con = dir / ("net.con.xml" + tag), tmp = dir / ("net.net.xml" + tag), log = dir / ("netconvert.log" + tag);
  if (!write_file(nod, spec.nodes_xml()) || !write_file(edg, spec.edges_xml()) ||
      !write_file(con, spec.connections_xml()))
    return Status::error(fmt::format("network cache: cannot write plain XML in {}", dir.string()));
  std::vector<std::string> argv = {"netconvert", "-n", nod.string(), "-e", edg.string(), "-x", con.string(),
                                   "-o", tmp.string()};
  for (const auto& o : netconvert_options(spec)) argv.push_back(o);
  int rc = run_program(argv, log);
  if (rc != 0 || !fs::exists(tmp, ec)) {
    std::string why = rc == 127 ? "netconvert not found (install sumo)" : first_error_line(log);
    fs::remove(tmp, ec);
    return Status::error(fmt::format("netconvert failed (exit {}): {}", rc, why));
  }
  fs::rename(tmp, net, ec);
  if (ec) return Status::error(fmt::format("network cache: cannot rename into {}: {}", net.string(), ec.message()));
  for (const auto& p : {nod, edg, con}) fs::rename(p, dir / p.stem(), ec);  // keep the inputs for humans
  fs::rename(log, dir / "netconvert.log", ec);
  return net.string();
}

}  // namespace cvla
