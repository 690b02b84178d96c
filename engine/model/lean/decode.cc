#include "engine/model/lean/decode.h"

namespace cvla::model {

int choose_token(const float* lp, int vocab, const std::vector<int>* allowed, const EngineSettings& s) {
  static const int true_id = Tokenizer::get().id("True");
  static const int reduce_id = Tokenizer::get().id(" reduce speed from ");
  static const int increase_id = Tokenizer::get().id(" increase speed from ");
  int best = -1;
  float best_logit = 0.0f;
  auto consider = [&](int t) {
    float l = lp[t];
    if (t == true_id && s.risk_margin > 0) l -= static_cast<float>(s.risk_margin);
    if ((t == reduce_id || t == increase_id) && s.action_margin > 0) l -= static_cast<float>(s.action_margin);
    if (best < 0 || l > best_logit) best = t, best_logit = l;
  };
  if (allowed) {
    for (int t : *allowed) consider(t);
  } else {
    consider(Tokenizer::kEos);
    for (int t = Tokenizer::kNumSpecial; t < vocab; ++t) consider(t);
  }
  return best;
}

}  // namespace cvla::model
