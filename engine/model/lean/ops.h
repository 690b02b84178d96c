// The lean path's kernels (Eigen, float32), each the counterpart of one libtorch op of the
// reference and tested against it (tests/model/lean_test.cc, LeanOps.*). Activations are matrices
// with one column per token (features x tokens, column-major). No kernel allocates: outputs and
// scratch are the caller's, sized as each function says.
#pragma once
#include <Eigen/Core>
#include <climits>
#include <vector>

namespace cvla::model::lean {

using Mat = Eigen::MatrixXf;
using Vec = Eigen::VectorXf;
using MatRef = Eigen::Ref<Mat>;
using CMatRef = Eigen::Ref<const Mat>;

// torch::nn::Linear: y = w x + b, w [out, in].
struct Linear {
  Mat w;
  Vec b;
};
void linear(const Linear& l, const CMatRef& x, MatRef y);

enum class Act { None, ReLU, SiLU, GELU };  // GELU: the exact (erf) form, at::gelu's default
void activate(Act a, MatRef x);

// at::layer_norm over each column (eps 1e-5); y may be x.
void layer_norm(const Vec& w, const Vec& b, const CMatRef& x, MatRef y);

// The reference's Mlp: Linear layers with `act` between them (none after the last).
struct Mlp {
  std::vector<Linear> layers;
  Act act = Act::ReLU;
  int in() const { return static_cast<int>(layers.front().w.cols()); }
  int out() const { return static_cast<int>(layers.back().w.rows()); }
  int widest_hidden() const;
};
// y (out x n) = mlp(x (in x n)); s0, s1: scratch of at least widest_hidden() x n each.
void mlp(const Mlp& m, const CMatRef& x, MatRef y, MatRef s0, MatRef s1);

// torch::conv2d with zero padding `pad` and `stride`, w [cout, cin*k*k] (the weight's rows).
// in: cin x (h * w) (channel-fastest, HWC); out: cout x (ho * wo); col: scratch (cin*k*k) x (ho * wo).
struct Conv {
  Mat w;
  Vec b;
  int cin = 0, cout = 0, k = 0, stride = 1, pad = 0;
  int out_size(int n) const { return (n + 2 * pad - k) / stride + 1; }
};
void conv2d(const Conv& c, const CMatRef& in, int h, int w, MatRef col, MatRef out);

// Which keys the query rows may see beyond causality: rows >= rows_from do not see absolute key
// positions [key_from, key_to) (the refinement queries under ModelConfig::refine_reads).
struct Hide {
  int rows_from = INT_MAX, key_from = 0, key_to = 0;
};
// Causal multi-head attention of n queries at absolute positions past .. past + n - 1 over keys
// 0 .. past + n - 1: q (d x n), k and v (d x >= past + n) caches, out (d x n), scores scratch
// (>= past + n) x n. softmax(q k^T / sqrt(d_head) + mask) v per head.
void attention(const CMatRef& q, const CMatRef& k, const CMatRef& v, int heads, int past, const Hide& hide,
               MatRef scores, MatRef out);

}  // namespace cvla::model::lean

namespace cvla::model::lean {
// Measured single-thread Eigen GEMM rate of this build (GFLOP/s), n x k @ k x m, median of reps:
// the lean path's floor, as measure_matmul_gflops is torch::mm's.
double measure_gemm_gflops(int n = 6400, int k = 128, int m = 512, int reps = 20);
}  // namespace cvla::model::lean
