// Python-compatible number rounding and formatting, so scores and messages match Bench2Drive's
// JSON digit for digit.
#pragma once
#include <string>

namespace cvla {

// Python's round(x, ndigits): correctly rounded on the exact binary value of x (ties to even on
// the exact decimal expansion, so round(2.675, 2) == 2.67 and round(0.125, 2) == 0.12).
// Negative ndigits round to tens, hundreds, ... like Python. NaN and infinities pass through.
double py_round(double x, int ndigits);

// Python's repr(float) / str(float): the shortest string that reads back to x, in fixed notation
// with at least one fractional digit ("1.0", "87.53") when 1e-4 <= |x| < 1e16, otherwise in
// exponent notation ("1e-05", "1.5e+16"); "nan", "inf", "-inf".
std::string py_repr(double x);

// Fixed notation with exactly `digits` decimals, correctly rounded (Python's format(x, ".3f")).
std::string fmt_fixed(double x, int digits);

// A coordinate of a Bench2Drive event message: repr(round(v, 3)) as Bench2Drive writes it,
// e.g. "1.5", "-7.0", "12.346".
std::string fmt_coord(double v);

// "(x=<x>, y=<y>, z=<z>)" with fmt_coord values.
std::string fmt_location(double x, double y, double z = 0.0);

}  // namespace cvla
