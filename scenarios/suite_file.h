// Suite files: the routes of a suite as human-readable, versioned TOML data
// (scenarios/data/<suite>.toml), written by a deterministic generator and validated on load.
//
// Format (version 1):
//
//   format = "criticvla-suite"
//   version = 1
//   suite = "b2d220"
//   description = "..."
//   seed = 220                      # generator seed the file was drawn with
//
//   [[route]]
//   index = 0                       # 0..N-1, in order
//   type = "ParkingCutIn"           # a Bench2Drive scenario type (the catalogue's name)
//   variant = 0                     # which of the type's routes in this suite (b2d220: 0..4)
//   seed = 123456789                # the route's seed: its geometry and parameters were drawn with it
//   weather = 15                    # weather preset id (scenarios/weather.h)
//   params = { direction = "left", length = 134, turn = 0 }   # the drawn parameters
//
// A suite may instead select routes of another suite (core44 = 44 routes of b2d220):
//
//   format = "criticvla-suite"
//   version = 1
//   suite = "core44"
//   base = "b2d220"                 # a suite file in the same folder
//   indices = [2, 4, 10, ...]       # route k of this suite is route indices[k] of the base
//
// A route is fully defined by suite + index + (run) seed: the file fixes type, geometry,
// parameters and weather; the run seed drives SUMO and the behaviours' random draws.
//
// Validation on load (errors are "<file>:<line>: <reason>"): the header; indices 0..N-1 in
// order; the type must be registered in the catalogue or be one of the 44 Bench2Drive types
// (whose builder may not exist yet: such a route loads, make_route reports it); every
// parameter of a registered type must be one of its ParamSpecs and inside its range; the
// weather preset must exist.
//
// Generation (`criticvla scenarios generate --suite NAME --out FILE [--seed N]`), per route from
// its own seed so routes never share random state:
//  - every ParamSpec is drawn: a choice uniformly; a numeric range uniformly, as an integer when
//    both bounds are integers, else rounded to 2 decimals;
//  - two numeric names are geometry with their own rules: `length` (route metres) and `turn`
//    (net turn in degrees, negative = left). In b2d220 they copy the original route's length and
//    turn (spec section 4) when inside the range; in train, `turn` is 0 with probability 0.65,
//    else +-U(45, 170) clipped to the range;
//  - weather: b2d220 keeps each original route's preset; train draws with the original mix;
//  - train: 20 variants per type; a draw equal to an evaluation route of its type (same type and
//    parameters) is redrawn, so train never contains an evaluation route.
// Types without a registered builder get entries without parameters: regenerate the file once
// their family is registered (other routes do not change, each has its own random stream).
//
// Where the files live: $CRITICVLA_DATA_DIR if set, else the `data` folder next to this source
// file (the source tree is compiled in: core/version.h source_dir()), so the binary works from any working directory.
#pragma once
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "core/status.h"
#include "scenarios/catalog.h"
#include "core/rng.h"

namespace cvla {

constexpr int kSuiteFormatVersion = 1;
constexpr int kTrainVariantsPerType = 20;

struct SuiteRoute {
  int index = 0;
  std::string type;
  int variant = 0;
  uint64_t seed = 0;
  int weather = 0;
  std::map<std::string, double> num;
  std::map<std::string, std::string> str;
  int line = 0;         // line of the entry in its file (0 when generated)
  int base_index = -1;  // selection suites: the route's index in the base suite
};

struct SuiteFile {
  std::string path;  // where it was read from ("" when generated)
  std::string suite;
  std::string description;
  int version = kSuiteFormatVersion;
  uint64_t seed = 0;
  // Selection suites (core44): the base suite and the chosen indices; `routes` then holds the
  // resolved base routes (index = position in the selection, base_index = base index).
  std::string base;
  std::vector<int> indices;
  std::vector<SuiteRoute> routes;
};

// The folder of the suite files and one suite's file in it.
std::string suite_data_dir();
std::string suite_file_path(const std::string& suite);

// Parses and validates suite text; `path` names the file in error messages. A selection suite
// is returned unresolved (routes empty): see load_suite_file.
Result<SuiteFile> parse_suite_text(const std::string& text, const std::string& path);
// Reads, parses and validates a file; a selection suite's base is loaded from the same folder
// and its routes resolved.
Result<SuiteFile> load_suite_file(const std::string& path);
// load_suite_file(suite_file_path(suite)), once per process (thread-safe cache).
Result<const SuiteFile*> cached_suite(const std::string& suite);

// The file text of a suite (routes, or base + indices for a selection suite).
std::string suite_file_text(const SuiteFile& s);

// The suites the generator knows: "b2d220", "core44", "train".
const std::vector<std::string>& generated_suite_names();
// Draws a suite. seed = 0 takes the suite's default (b2d220: 220, train: 7). `train` checks its
// draws against the b2d220 file in suite_data_dir() (or a fresh b2d220 draw when it is absent).
Result<SuiteFile> generate_suite(const std::string& name, uint64_t seed = 0);

// Draws one route's parameters for a type; `original` = the b2d220 route whose geometry to copy
// (nullptr: draw the geometry too).
struct B2dRouteFacts;
void draw_params(const ScenarioType& t, Rng& rng, const B2dRouteFacts* original, SuiteRoute* out);

// Same type and the same parameters (the definition of "the same route" for train vs eval).
bool same_scenario(const SuiteRoute& a, const SuiteRoute& b);

// The catalogue's view of a route: parameters, weather, seeds.
ScenarioParams to_params(const SuiteFile& s, const SuiteRoute& r, uint64_t run_seed);

}  // namespace cvla
