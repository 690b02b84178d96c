// TOML reading helpers shared by the files that read TOML (campaign specs, the model recipe,
// suite files). Header-only: include it only where toml++ is (its users link tomlplusplus).
#pragma once
#include <fmt/format.h>

#include <optional>
#include <string>
#include <toml++/toml.h>

namespace cvla {

// A scalar as the text `--set key=value` carries: strings as they are, integers in decimal,
// floats in their shortest round-trip form, booleans as true / false; nullopt for tables, arrays
// and dates.
inline std::optional<std::string> toml_scalar_text(const toml::node& n) {
  if (auto* s = n.as_string()) return s->get();
  if (auto* i = n.as_integer()) return std::to_string(i->get());
  if (auto* f = n.as_floating_point()) return fmt::format("{}", f->get());
  if (auto* b = n.as_boolean()) return std::string(b->get() ? "true" : "false");
  return std::nullopt;
}

}  // namespace cvla
