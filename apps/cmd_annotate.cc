// criticvla annotate: the CriticDrive critic reasoning creator over JSON lines (the stable
// interface of ../shared/spec/criticdrive.md): one input object per line in, one annotation per
// line out. A malformed line stops the run with a one-line error naming the line and the field
// (exit 2); every annotation before it has been written.
#include <fstream>
#include <iostream>
#include <memory>

#include "apps/commands.h"
#include "engine/criticdrive/annotate_io.h"

namespace cvla::app {

namespace {
struct AnnotateOptions {
  std::string in = "-", out = "-", format = "json";
};
}  // namespace

void add_annotate_commands(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "annotate", "Annotate rough actions against expert actions (CriticDrive critic): JSON lines in, JSON lines out");
  auto o = std::make_shared<AnnotateOptions>();
  cmd->add_option("--in", o->in, "Input file of JSON lines, - for stdin (default)");
  cmd->add_option("--out", o->out, "Output file, - for stdout (default)");
  cmd->add_option("--format", o->format, "json: one object per line (default); text: critique and detail block")
      ->check(CLI::IsMember({"json", "text"}));
  cmd->callback([o] {
    std::ios::sync_with_stdio(false);
    std::ifstream fin;
    std::istream* in = &std::cin;
    if (o->in != "-") {
      fin.open(o->in);
      if (!fin) return fail(kExitBadInput, "annotate: cannot open --in " + o->in);
      in = &fin;
    }
    std::ofstream fout;
    std::ostream* out = &std::cout;
    if (o->out != "-") {
      fout.open(o->out, std::ios::trunc);
      if (!fout) return fail(kExitBadInput, "annotate: cannot write --out " + o->out);
      out = &fout;
    }
    auto format = o->format == "text" ? criticdrive::AnnotateFormat::Text : criticdrive::AnnotateFormat::Json;
    Status st = criticdrive::annotate_stream(*in, *out, format);
    if (!st) return fail(kExitBadInput, "annotate: " + st.message());
    if (!*out) return fail(kExitFailed, "annotate: write error on " + o->out);
  });
  try {
    add_bench_annotate_command(*app.get_subcommand("bench"));
  } catch (const CLI::OptionNotFound&) {
    // `bench` is registered first in main; without it there is no `bench annotate`.
  }
}

}  // namespace cvla::app
