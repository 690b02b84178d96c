// The critique decoding both backends run (no libtorch): the loop over the template's grammar and
// the choice of a token from the logits, so that the reference and the lean path take the same
// path through a critique by construction and differ only in how they compute the logits.
#pragma once
#include <vector>

#include "engine/model/config.h"
#include "engine/model/tokenizer.h"

namespace cvla::model {

// The decision among `allowed` (nullptr: EOS and every non-special token, free decoding) over
// `logits` [vocab]: the largest, the first of equals; "True" must lead by risk_margin and
// " reduce speed from " / " increase speed from " by action_margin.
int choose_token(const float* logits, int vocab, const std::vector<int>* allowed, const EngineSettings& s);

// Generates BOS .. EOS into `ids` (empty on entry) with at most max_text tokens between them.
// Constrained: template tokens are pushed as forced, decisions taken by decide(&allowed); free:
// every token by decide(nullptr). push(t) appends t to ids (the caller runs pending ids through
// the backbone in its decide); decide pushes its choice and returns it. Returns false when the
// cap cut the critique (EOS then forced).
template <class Push, class Decide>
bool decode_critique(bool constrained, int max_text, const std::vector<int>& ids, Push push, Decide decide) {
  auto text_full = [&] { return static_cast<int>(ids.size()) - 1 >= max_text; };
  CritiqueGrammar g;
  push(Tokenizer::kBos);
  if (constrained) (void)g.advance(Tokenizer::kBos);
  while (true) {
    if (constrained) {
      auto n = g.next();
      while (n.forced >= 0 && n.forced != Tokenizer::kEos && !text_full()) {
        push(n.forced);
        (void)g.advance(n.forced);
        n = g.next();
      }
      if (n.forced == Tokenizer::kEos) {
        push(Tokenizer::kEos);
        return true;
      }
      if (text_full()) {
        push(Tokenizer::kEos);
        return false;
      }
      (void)g.advance(decide(&n.allowed));
    } else {
      if (text_full()) {
        push(Tokenizer::kEos);
        return false;
      }
      if (decide(nullptr) == Tokenizer::kEos) return true;
    }
  }
}

}  // namespace cvla::model
