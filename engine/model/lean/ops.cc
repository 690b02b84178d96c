#include "engine/model/lean/ops.h"

#include <algorithm>
#include <chrono>
#include <cmath>

namespace cvla::model::lean {

void linear(const Linear& l, const CMatRef& x, MatRef y) {
  y.noalias() = l.w * x;
  y.colwise() += l.b;
}

void activate(Act a, MatRef x) {
  switch (a) {
    case Act::None: return;
    case Act::ReLU: x = x.cwiseMax(0.0f); return;
    case Act::SiLU: x = x.array() / (1.0f + (-x.array()).exp()); return;
    case Act::GELU:
      x = x.unaryExpr([](float v) { return v * 0.5f * (1.0f + std::erf(v * static_cast<float>(M_SQRT1_2))); });
      return;
  }
}

void layer_norm(const Vec& w, const Vec& b, const CMatRef& x, MatRef y) {
  const float n = static_cast<float>(x.rows());
  for (Eigen::Index j = 0; j < x.cols(); ++j) {
    const float mean = x.col(j).sum() / n;
    const float var = (x.col(j).array() - mean).square().sum() / n;
    const float rstd = 1.0f / std::sqrt(var + 1e-5f);
    y.col(j) = ((x.col(j).array() - mean) * rstd * w.array() + b.array()).matrix();
  }
}

int Mlp::widest_hidden() const {
  int m = 0;
  for (size_t i = 0; i + 1 < layers.size(); ++i) m = std::max(m, static_cast<int>(layers[i].w.rows()));
  return m;
}

void mlp(const Mlp& m, const CMatRef& x, MatRef y, MatRef s0, MatRef s1) {
  const Eigen::Index n = x.cols();
  const size_t L = m.layers.size();
  if (L == 1) return linear(m.layers[0], x, y);
  MatRef bufs[2] = {s0, s1};
  for (size_t i = 0; i < L; ++i) {
    const Linear& l = m.layers[i];
    const Eigen::Index rows = l.w.rows(), cols = l.w.cols();
    if (i + 1 == L) {
      linear(l, bufs[(i + 1) % 2].topLeftCorner(cols, n), y);
    } else {
      auto dst = bufs[i % 2].topLeftCorner(rows, n);
      if (i == 0) linear(l, x, dst);
      else linear(l, bufs[(i + 1) % 2].topLeftCorner(cols, n), dst);
      activate(m.act, dst);
    }
  }
}

void conv2d(const Conv& c, const CMatRef& in, int h, int w, MatRef col, MatRef out) {
  const int ho = c.out_size(h), wo = c.out_size(w), k = c.k;
  // im2col: row (ci * k + ky) * k + kx, column oy * wo + ox (torch's weight and token orders).
  for (int oy = 0; oy < ho; ++oy)
    for (int ox = 0; ox < wo; ++ox) {
      float* dst = col.col(oy * wo + ox).data();
      for (int ky = 0; ky < k; ++ky) {
        const int iy = oy * c.stride - c.pad + ky;
        for (int kx = 0; kx < k; ++kx) {
          const int ix = ox * c.stride - c.pad + kx;
          const bool inside = iy >= 0 && iy < h && ix >= 0 && ix < w;
          const float* src = inside ? in.col(iy * w + ix).data() : nullptr;
          for (int ci = 0; ci < c.cin; ++ci) dst[(ci * k + ky) * k + kx] = inside ? src[ci] : 0.0f;
        }
      }
    }
  const Eigen::Index n = static_cast<Eigen::Index>(ho) * wo;
  out.noalias() = c.w * col.topLeftCorner(c.w.cols(), n);
  out.colwise() += c.b;
}

void attention(const CMatRef& q, const CMatRef& k, const CMatRef& v, int heads, int past, const Hide& hide,
               MatRef scores, MatRef out) {
  const int d = static_cast<int>(q.rows()), n = static_cast<int>(q.cols()), dh = d / heads, L = past + n;
  const float scale = 1.0f / std::sqrt(static_cast<float>(dh));
  for (int hd = 0; hd < heads; ++hd) {
    auto s = scores.topLeftCorner(L, n);
    s.noalias() = k.block(hd * dh, 0, dh, L).transpose() * q.middleRows(hd * dh, dh);
    for (int i = 0; i < n; ++i) {
      const int seen = past + i + 1;  // causal: keys 0 .. past + i
      float* c = s.col(i).data();
      const bool hidden = i >= hide.rows_from;
      auto visible = [&](int j) { return j < seen && !(hidden && j >= hide.key_from && j < hide.key_to); };
      float mx = -INFINITY;
      for (int j = 0; j < L; ++j)
        if (visible(j)) mx = std::max(mx, c[j] * scale);
      float sum = 0;
      for (int j = 0; j < L; ++j) {
        c[j] = visible(j) ? std::exp(c[j] * scale - mx) : 0.0f;
        sum += c[j];
      }
      const float inv = 1.0f / sum;
      for (int j = 0; j < L; ++j) c[j] *= inv;
    }
    out.middleRows(hd * dh, dh).noalias() = v.block(hd * dh, 0, dh, L) * s;
  }
}

double measure_gemm_gflops(int n, int k, int m, int reps) {
  Mat a = Mat::Random(k, n), w = Mat::Random(m, k), c(m, n);
  for (int i = 0; i < 3; ++i) c.noalias() = w * a;
  std::vector<double> t;
  for (int i = 0; i < reps; ++i) {
    auto t0 = std::chrono::steady_clock::now();
    c.noalias() = w * a;
    t.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  }
  std::sort(t.begin(), t.end());
  return 2.0 * n * k * m / t[t.size() / 2] / 1e9;
}

}  // namespace cvla::model::lean
