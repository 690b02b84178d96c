// The critique language: a fixed vocabulary over the one canonical template of
// shared/spec/criticdrive.md, and the grammar of that template (for constrained decoding and for
// checking that a generated critique is well formed). No libtorch here.
//
// Template (one line break between the two lines):
//   risk: collision=True speed=False direction=False pedestrian=False stop_sign=False traffic_light=False
//   action: reduce speed from 7.4 m/s to 3.5 m/s; collision risk with vehicle, proceed with caution and yield
//
// Tokens are pieces of the template, including their surrounding spaces, so that decoding is plain
// concatenation and encoding is greedy longest match (exact round trip for every encodable text).
// Numbers are written digit by digit with "." as its own token: "12.5" -> "1" "2" "." "5"; the
// grammar allows 1-3 integer digits (no leading zero) and exactly one decimal.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "core/status.h"

namespace cvla::model {

class Tokenizer {
 public:
  // Special tokens, fixed ids.
  static constexpr int kPad = 0, kBos = 1, kEos = 2;
  static constexpr int kCriticPrompt = 3;    // the Stage-2 prompt, language critic
  static constexpr int kImplicitPrompt = 4;  // the Stage-2 prompt, implicit critic (no language)
  static constexpr int kNumSpecial = 5;

  // The one vocabulary (built once).
  static const Tokenizer& get();

  int size() const { return static_cast<int>(pieces_.size()); }
  const std::string& piece(int id) const { return pieces_.at(static_cast<size_t>(id)); }
  // Id of an exact piece, -1 if none.
  int id(const std::string& piece) const;
  bool is_special(int id) const { return id >= 0 && id < kNumSpecial; }
  // "critique-v1:<hash of the pieces>": stored in checkpoints so a vocabulary change is caught.
  const std::string& version() const { return version_; }

  // Text -> ids (no BOS/EOS). Fails with the offset and the text there when a part matches no piece.
  Result<std::vector<int>> encode(const std::string& text) const;
  // Ids -> text; special tokens are skipped.
  std::string decode(const std::vector<int>& ids) const;

 private:
  Tokenizer();
  std::vector<std::string> pieces_;
  std::string version_;
};

// The six risks in the template's order.
extern const char* const kRiskNames[6];
// Collision classes the template can name.
extern const char* const kCollisionClasses[4];

// The template's grammar as a state machine over token ids, starting before BOS and ending after
// EOS. At each point the next token is either forced (template text) or one of a set (a decision:
// True/False, which action phrase, a digit, a class, a side).
class CritiqueGrammar {
 public:
  struct Next {
    bool done = false;         // EOS consumed
    int forced = -1;           // >= 0: the only valid token
    std::vector<int> allowed;  // when forced < 0 and not done: the valid tokens
  };
  CritiqueGrammar();
  Next next() const;
  // Consumes one token; an error (naming the token) if the grammar does not allow it here.
  Status advance(int token);
  bool done() const { return state_ == State::Done; }

 private:
  enum class State {
    Bos, RiskHeader, RiskName, RiskValue, Newline, ActionHeader, Longitudinal, Number, Mps, To,
    Semicolon, Lateral, Class, ProceedPhrase, Side, Eos, Done
  };
  State state_ = State::Bos;
  int risk_ = 0;          // which risk name/value comes next
  int longitudinal_ = -1; // 0 reduce, 1 increase, 2 maintain
  int number_ = 0;        // which number (0 first, 1 second)
  int int_digits_ = 0;    // integer digits written so far in the current number
  bool after_point_ = false;
  bool leading_zero_ = false;
};

// True when `ids` (optionally starting with BOS, optionally ending with EOS) follow the template.
bool well_formed_ids(const std::vector<int>& ids);
// True when the text encodes and follows the template.
bool well_formed(const std::string& text);

}  // namespace cvla::model
