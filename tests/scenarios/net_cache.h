// The network cache folder the scenario tests of one test process share (netconvert output,
// keyed by the network's content, so sharing it only saves compiles).
#pragma once
#include <unistd.h>

#include <filesystem>
#include <string>

namespace cvla::testing {

inline const std::string& scenario_net_cache() {
  static const std::string dir = [] {
    namespace fs = std::filesystem;
    std::string d = (fs::temp_directory_path() / ("cvla-scen-cache-" + std::to_string(getpid()))).string();
    fs::create_directories(d);
    return d;
  }();
  return dir;
}

}  // namespace cvla::testing
