#include "engine/model/tokenizer.h"

#include <algorithm>
#include <stdexcept>

#include "core/hash.h"

namespace cvla::model {

const char* const kRiskNames[6] = {"collision",  "speed",     "direction",
                                   "pedestrian", "stop_sign", "traffic_light"};
const char* const kCollisionClasses[4] = {"vehicle", "pedestrian", "bicycle", "static"};

namespace {

// Pieces after the specials, in id order. Changing this list changes Tokenizer::version() and
// makes older checkpoints fail to load with a clear message.
const char* const kPieces[] = {
    "risk:", " collision=", " speed=", " direction=", " pedestrian=", " stop_sign=",
    " traffic_light=", "True", "False", "\n", "action:", " reduce speed from ",
    " increase speed from ", " maintain speed at ", "0", "1", "2", "3", "4", "5", "6", "7", "8",
    "9", ".", " m/s", " to ", ";", " collision risk with ", "vehicle", "pedestrian", "bicycle",
    "static", ", proceed with caution and yield", " adjust direction to the ", "left", "right",
    " maintain direction"};

int tok(const char* piece) {
  int id = Tokenizer::get().id(piece);
  if (id < 0) throw std::logic_error(std::string("tokenizer: no piece '") + piece + "'");
  return id;
}

struct Ids {
  int risk_header, risk_name[6], true_, false_, newline, action_header, longitudinal[3], digit[10],
      point, mps, to, semicolon, lateral[3], cls[4], proceed, side[2];
  Ids() {
    risk_header = tok("risk:");
    for (int i = 0; i < 6; ++i) risk_name[i] = tok((std::string(" ") + kRiskNames[i] + "=").c_str());
    true_ = tok("True"), false_ = tok("False"), newline = tok("\n"), action_header = tok("action:");
    longitudinal[0] = tok(" reduce speed from "), longitudinal[1] = tok(" increase speed from ");
    longitudinal[2] = tok(" maintain speed at ");
    for (int d = 0; d < 10; ++d) digit[d] = tok(std::to_string(d).c_str());
    point = tok("."), mps = tok(" m/s"), to = tok(" to "), semicolon = tok(";");
    lateral[0] = tok(" collision risk with "), lateral[1] = tok(" adjust direction to the ");
    lateral[2] = tok(" maintain direction");
    for (int c = 0; c < 4; ++c) cls[c] = tok(kCollisionClasses[c]);
    proceed = tok(", proceed with caution and yield");
    side[0] = tok("left"), side[1] = tok("right");
  }
};

const Ids& ids() {
  static const Ids i;
  return i;
}

int index_of(const int* arr, int n, int v) {
  for (int i = 0; i < n; ++i)
    if (arr[i] == v) return i;
  return -1;
}

}  // namespace

Tokenizer::Tokenizer() {
  pieces_ = {"<pad>", "<bos>", "<eos>", "<critic>", "<implicit>"};
  for (const char* p : kPieces) pieces_.emplace_back(p);
  std::string all;
  for (const auto& p : pieces_) all += p + '\x1f';
  version_ = "critique-v1:" + hex64(fnv1a64(all));
}

const Tokenizer& Tokenizer::get() {
  static const Tokenizer t;
  return t;
}

int Tokenizer::id(const std::string& piece) const {
  for (size_t i = 0; i < pieces_.size(); ++i)
    if (pieces_[i] == piece) return static_cast<int>(i);
  return -1;
}

Result<std::vector<int>> Tokenizer::encode(const std::string& text) const {
  std::vector<int> out;
  size_t pos = 0;
  while (pos < text.size()) {
    int best = -1;
    size_t best_len = 0;
    for (int i = kNumSpecial; i < size(); ++i) {
      const auto& p = pieces_[static_cast<size_t>(i)];
      if (p.size() > best_len && text.compare(pos, p.size(), p) == 0) best = i, best_len = p.size();
    }
    if (best < 0) {
      std::string near = text.substr(pos, 20);
      std::replace(near.begin(), near.end(), '\n', ' ');
      return Status::error("critique text: no token matches at offset " + std::to_string(pos) +
                           " ('" + near + "')");
    }
    out.push_back(best);
    pos += best_len;
  }
  return out;
}

std::string Tokenizer::decode(const std::vector<int>& ids) const {
  std::string s;
  for (int i : ids)
    if (i >= kNumSpecial && i < size()) s += pieces_[static_cast<size_t>(i)];
  return s;
}

// ---------------------------------------------------------------------------------------------

CritiqueGrammar::CritiqueGrammar() { (void)ids(); }

// Speeds are average speeds of a plan (m/s, one decimal): 3 integer digits cover any rough plan,
// however wrong (999.9 m/s).
constexpr int kMaxIntDigits = 3;

CritiqueGrammar::Next CritiqueGrammar::next() const {
  const Ids& I = ids();
  Next n;
  auto digits = [&] { return std::vector<int>(I.digit, I.digit + 10); };
  switch (state_) {
    case State::Bos: n.forced = Tokenizer::kBos; break;
    case State::RiskHeader: n.forced = I.risk_header; break;
    case State::RiskName: n.forced = I.risk_name[risk_]; break;
    case State::RiskValue: n.allowed = {I.true_, I.false_}; break;
    case State::Newline: n.forced = I.newline; break;
    case State::ActionHeader: n.forced = I.action_header; break;
    case State::Longitudinal: n.allowed = {I.longitudinal, I.longitudinal + 3}; break;
    case State::Number:
      if (after_point_ || int_digits_ == 0) {
        n.allowed = digits();
      } else if (int_digits_ >= kMaxIntDigits || leading_zero_) {
        n.forced = I.point;
      } else {
        n.allowed = digits();
        n.allowed.push_back(I.point);
      }
      break;
    case State::Mps: n.forced = I.mps; break;
    case State::To: n.forced = I.to; break;
    case State::Semicolon: n.forced = I.semicolon; break;
    case State::Lateral: n.allowed = {I.lateral, I.lateral + 3}; break;
    case State::Class: n.allowed = {I.cls, I.cls + 4}; break;
    case State::ProceedPhrase: n.forced = I.proceed; break;
    case State::Side: n.allowed = {I.side, I.side + 2}; break;
    case State::Eos: n.forced = Tokenizer::kEos; break;
    case State::Done: n.done = true; break;
  }
  return n;
}

Status CritiqueGrammar::advance(int token) {
  const Ids& I = ids();
  Next n = next();
  bool ok = n.forced >= 0 ? token == n.forced
                          : std::find(n.allowed.begin(), n.allowed.end(), token) != n.allowed.end();
  if (!ok || n.done) {
    const auto& t = Tokenizer::get();
    std::string name = token >= 0 && token < t.size() ? t.piece(token) : std::to_string(token);
    if (name == "\n") name = "\\n";
    return Status::error("critique grammar: token '" + name + "' not allowed here");
  }
  switch (state_) {
    case State::Bos: state_ = State::RiskHeader; break;
    case State::RiskHeader: state_ = State::RiskName; break;
    case State::RiskName: state_ = State::RiskValue; break;
    case State::RiskValue:
      state_ = ++risk_ < 6 ? State::RiskName : State::Newline;
      break;
    case State::Newline: state_ = State::ActionHeader; break;
    case State::ActionHeader: state_ = State::Longitudinal; break;
    case State::Longitudinal:
      longitudinal_ = index_of(I.longitudinal, 3, token);
      state_ = State::Number, number_ = 0, int_digits_ = 0, after_point_ = false;
      break;
    case State::Number:
      if (token == I.point) {
        after_point_ = true;
      } else if (after_point_) {
        state_ = State::Mps;
      } else {
        if (int_digits_ == 0) leading_zero_ = token == I.digit[0];
        ++int_digits_;
      }
      break;
    case State::Mps:
      state_ = (number_ == 0 && longitudinal_ != 2) ? State::To : State::Semicolon;
      break;
    case State::To:
      state_ = State::Number, number_ = 1, int_digits_ = 0, after_point_ = false;
      break;
    case State::Semicolon: state_ = State::Lateral; break;
    case State::Lateral: {
      int l = index_of(I.lateral, 3, token);
      state_ = l == 0 ? State::Class : l == 1 ? State::Side : State::Eos;
      break;
    }
    case State::Class: state_ = State::ProceedPhrase; break;
    case State::ProceedPhrase: state_ = State::Eos; break;
    case State::Side: state_ = State::Eos; break;
    case State::Eos: state_ = State::Done; break;
    case State::Done: break;
  }
  return Status::ok();
}

bool well_formed_ids(const std::vector<int>& ids_in) {
  CritiqueGrammar g;
  size_t i = 0;
  if (ids_in.empty() || ids_in[0] != Tokenizer::kBos) (void)g.advance(Tokenizer::kBos);
  for (; i < ids_in.size(); ++i)
    if (!g.advance(ids_in[i])) return false;
  if (!g.done()) (void)g.advance(Tokenizer::kEos);
  return g.done();
}

bool well_formed(const std::string& text) {
  auto enc = Tokenizer::get().encode(text);
  return enc && well_formed_ids(*enc);
}

}  // namespace cvla::model
