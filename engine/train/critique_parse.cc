#include "engine/train/critique_parse.h"

#include <fmt/format.h>

#include "engine/model/tokenizer.h"

namespace cvla::train {

Result<ParsedCritique> parse_critique(const std::string& text) {
  ParsedCritique out;
  const std::string line = text.substr(0, text.find('\n'));
  const std::string head = "risk:";
  if (line.compare(0, head.size(), head) != 0) return Status::error("critique: does not start with 'risk:'");
  size_t pos = head.size();
  for (int i = 0; i < 6; ++i) {
    const std::string want = std::string(" ") + model::kRiskNames[i] + "=";
    if (line.compare(pos, want.size(), want) != 0)
      return Status::error(fmt::format("critique: expected '{}' at offset {}", want.substr(1), pos + 1));
    pos += want.size();
    if (line.compare(pos, 4, "True") == 0) {
      out.risks[static_cast<size_t>(i)] = true;
      pos += 4;
    } else if (line.compare(pos, 5, "False") == 0) {
      pos += 5;
    } else {
      return Status::error(fmt::format("critique: {} is neither True nor False", model::kRiskNames[i]));
    }
  }
  if (pos != line.size()) return Status::error(fmt::format("critique: unexpected text after the risks at offset {}", pos));
  auto nl = text.find('\n');
  if (nl != std::string::npos) {
    std::string act = text.substr(nl + 1);
    const std::string ah = "action: ";
    if (act.compare(0, ah.size(), ah) == 0) {
      act = act.substr(ah.size());
      auto semi = act.find("; ");
      out.longitudinal = act.substr(0, semi);
      if (semi != std::string::npos) out.lateral = act.substr(semi + 2);
    }
  }
  return out;
}

}  // namespace cvla::train
