#include "core/pyround.h"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>

namespace cvla {

namespace {

// CPython's bounds (floatobject.c): beyond them the result is x itself, or a signed zero.
constexpr int kNdigitsMax = 323;
constexpr int kNdigitsMin = -308;

std::string printf_fixed(double x, int digits) {
  int n = std::snprintf(nullptr, 0, "%.*f", digits, x);
  std::string s(static_cast<size_t>(n) + 1, '\0');
  std::snprintf(s.data(), s.size(), "%.*f", digits, x);
  s.resize(static_cast<size_t>(n));
  return s;
}

// Rounds |x| to a multiple of 10^k (k >= 1), ties to even, on the exact binary value.
double round_to_tens(double x, int k) {
  const bool neg = std::signbit(x);
  const double ax = std::fabs(x);
  const double ip = std::trunc(ax);
  const bool has_fraction = (ax - ip) != 0.0;  // exact: ax - trunc(ax) is representable
  std::string digits = printf_fixed(ip, 0);    // an integral double prints exactly
  if (digits.size() < static_cast<size_t>(k) + 1)
    digits.insert(0, static_cast<size_t>(k) + 1 - digits.size(), '0');
  std::string head = digits.substr(0, digits.size() - k);
  std::string tail = digits.substr(digits.size() - k);
  std::string half = "5" + std::string(static_cast<size_t>(k - 1), '0');
  int cmp = tail.compare(half);
  bool up = cmp > 0 || (cmp == 0 && has_fraction) ||
            (cmp == 0 && !has_fraction && ((head.back() - '0') % 2 == 1));
  if (up) {  // decimal increment of head
    int i = static_cast<int>(head.size()) - 1;
    while (i >= 0 && head[i] == '9') head[i--] = '0';
    if (i < 0) head.insert(0, "1");
    else ++head[i];
  }
  std::string out = (neg ? "-" : "") + head + std::string(static_cast<size_t>(k), '0');
  return std::strtod(out.c_str(), nullptr);
}

}  // namespace

double py_round(double x, int ndigits) {
  if (!std::isfinite(x) || x == 0.0) return x;
  if (ndigits > kNdigitsMax) return x;
  if (ndigits < kNdigitsMin) return 0.0 * x;
  if (ndigits < 0) return round_to_tens(x, -ndigits);
  // glibc's printf rounds the exact binary value correctly (ties to even), as CPython's dtoa.
  return std::strtod(printf_fixed(x, ndigits).c_str(), nullptr);
}

std::string py_repr(double x) {
  if (std::isnan(x)) return "nan";
  if (std::isinf(x)) return x > 0 ? "inf" : "-inf";
  if (x == 0.0) return std::signbit(x) ? "-0.0" : "0.0";
  // Shortest round-tripping significand: the correctly rounded p-digit form for the smallest p.
  char buf[64];
  for (int p = 0; p <= 16; ++p) {
    std::snprintf(buf, sizeof buf, "%.*e", p, x);
    if (std::strtod(buf, nullptr) == x) break;
  }
  std::string s(buf);
  bool neg = s[0] == '-';
  if (neg) s.erase(0, 1);
  size_t epos = s.find('e');
  int exp10 = std::atoi(s.c_str() + epos + 1);
  std::string digits;
  for (size_t i = 0; i < epos; ++i)
    if (s[i] != '.') digits += s[i];
  while (digits.size() > 1 && digits.back() == '0') digits.pop_back();
  const int decpt = exp10 + 1;  // position of the decimal point relative to the digits
  std::string out;
  if (decpt <= -4 || decpt > 16) {
    out = digits.substr(0, 1);
    if (digits.size() > 1) out += "." + digits.substr(1);
    int e = decpt - 1;
    char eb[16];
    std::snprintf(eb, sizeof eb, "e%c%02d", e < 0 ? '-' : '+', std::abs(e));
    out += eb;
  } else if (decpt <= 0) {
    out = "0." + std::string(static_cast<size_t>(-decpt), '0') + digits;
  } else if (static_cast<size_t>(decpt) >= digits.size()) {
    out = digits + std::string(decpt - digits.size(), '0') + ".0";
  } else {
    out = digits.substr(0, decpt) + "." + digits.substr(decpt);
  }
  return neg ? "-" + out : out;
}

std::string fmt_fixed(double x, int digits) {
  if (!std::isfinite(x)) return py_repr(x);
  return printf_fixed(x, digits < 0 ? 0 : digits);
}

// Bench2Drive formats locations as the Python repr of the value rounded to 3 decimals.
std::string fmt_coord(double v) { return py_repr(py_round(v, 3)); }

std::string fmt_location(double x, double y, double z) {
  return "(x=" + fmt_coord(x) + ", y=" + fmt_coord(y) + ", z=" + fmt_coord(z) + ")";
}

}  // namespace cvla
