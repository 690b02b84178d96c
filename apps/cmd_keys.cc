// criticvla keys: CURVE key pairs for remote workers (coordinator/curve.h). Each NAME gives
// DIR/NAME.pub (0644) and DIR/NAME.secret (0600). Put the workers' .pub files in the folder the
// coordinator gets as --curve-allowed; give each worker its .secret and coordinator.pub.
#include <fmt/format.h>

#include <iostream>

#include "apps/commands.h"
#include "coordinator/curve.h"

namespace cvla::app {

void add_keys_commands(CLI::App& app) {
  auto* k = app.add_subcommand("keys", "Make CURVE key pairs (Z85 text files) for the coordinator and workers");
  struct Opts {
    std::string out;
    std::vector<std::string> names;
    bool force = false;
  };
  auto o = std::make_shared<Opts>();
  k->add_option("--out", o->out, "Folder for the key files")->required();
  k->add_option("--name", o->names, "Key pair names (default: coordinator worker)");
  k->add_flag("--force", o->force, "Replace existing key files");
  k->callback([o] {
    std::vector<std::string> names = o->names.empty() ? std::vector<std::string>{"coordinator", "worker"} : o->names;
    for (const auto& n : names) {
      auto kp = write_keypair(o->out, n, o->force);
      if (!kp) return fail(kExitBadInput, kp.message());
      std::cout << fmt::format("{}: {}/{}.pub  {}/{}.secret (mode 0600)  public {}\n", n, o->out, n, o->out, n,
                               kp->public_z85);
    }
  });
}

}  // namespace cvla::app
