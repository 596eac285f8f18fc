// Graph-network operations (fgn/nn/ops.hpp).
// CPU, double: every backward against central finite differences; forwards against reference loops;
// += and = semantics, null outputs, zero sizes, shape errors; Adam against a hand-computed sequence.
// CPU vector kernels (float and double): the scalar loops' numbers to the last bit with every
// instruction set.
// CUDA: float results against the CPU's float results, bit-identical reruns, the same semantics, and
// double rejected.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <functional>
#include <limits>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include "cpu_isa.hpp"
#include "fgn/buffer.hpp"
#include "fgn/context.hpp"
#include "fgn/error.hpp"
#include "fgn/nn/ops.hpp"
#include "test_util.hpp"

namespace fgn::nn {
namespace {

using u32 = std::uint32_t;

std::vector<double> random_values(std::size_t n, unsigned seed, double lo = -1.0, double hi = 1.0) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(lo, hi);
  std::vector<double> v(n);
  for (auto& x : v) x = u(rng);
  return v;
}

// Magnitudes in [0.1, 1] with random signs: away from ReLU's kink by far more than the step h.
std::vector<double> away_from_zero(std::size_t n, unsigned seed) {
  std::vector<double> v = random_values(n, seed, 0.1, 1.0);
  std::mt19937 rng(seed + 7);
  for (auto& x : v)
    if (rng() & 1u) x = -x;
  return v;
}

template <class T>
std::vector<T> cast(const std::vector<double>& v) {
  return std::vector<T>(v.begin(), v.end());
}

// Doubles that floats represent exactly, so float and double runs see the same inputs.
std::vector<double> float_exact(const std::vector<double>& v) {
  const std::vector<float> f = cast<float>(v);
  return std::vector<double>(f.begin(), f.end());
}

template <class T>
std::vector<double> magnitudes(const std::vector<T>& v) {
  std::vector<double> a(v.size());
  for (std::size_t i = 0; i < v.size(); ++i) a[i] = std::abs(static_cast<double>(v[i]));
  return a;
}

template <class T>
MatrixView<T> mv(std::vector<T>& v, u32 rows, u32 cols) {
  return {v.data(), rows, cols};
}
template <class T>
MatrixView<const T> cv(const std::vector<T>& v, u32 rows, u32 cols) {
  return {v.data(), rows, cols};
}
template <class T>
MatrixView<T> mv(Buffer<T>& b, u32 rows, u32 cols) {
  return {b.data(), rows, cols};
}
template <class T>
MatrixView<const T> cv(const Buffer<T>& b, u32 rows, u32 cols) {
  return {b.data(), rows, cols};
}

double dot(const std::vector<double>& a, const std::vector<double>& b) {
  double s = 0.0;
  for (std::size_t i = 0; i < a.size(); ++i) s += a[i] * b[i];
  return s;
}

// Central differences of loss() in every entry of theta, against the analytic gradient. Each operation
// is affine or quadratic in each of its inputs, so the difference quotient has no truncation error;
// what remains is rounding in L, about 1e-16·|L|/h ≈ 1e-10 here, well inside the tolerance.
void check_gradient(const std::string& what, std::vector<double>& theta, const std::vector<double>& grad,
                    const std::function<double()>& loss) {
  constexpr double h = 1e-6, tol = 1e-7;
  ASSERT_EQ(theta.size(), grad.size()) << what;
  for (std::size_t i = 0; i < theta.size(); ++i) {
    const double saved = theta[i];
    theta[i] = saved + h;
    const double lp = loss();
    theta[i] = saved - h;
    const double lm = loss();
    theta[i] = saved;
    const double fd = (lp - lm) / (2 * h);
    EXPECT_NEAR(grad[i], fd, tol * std::max(1.0, std::abs(fd))) << what << "[" << i << "]";
  }
}

template <class T>
void expect_bitwise(const std::vector<T>& a, const std::vector<T>& b, const std::string& what) {
  ASSERT_EQ(a.size(), b.size()) << what;
  EXPECT_TRUE(a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(T)) == 0) << what << " differs";
}

void expect_all(const std::vector<double>& v, double value, const std::string& what) {
  for (std::size_t i = 0; i < v.size(); ++i) EXPECT_EQ(v[i], value) << what << "[" << i << "]";
}

// ----- graphs -----------------------------------------------------------------------------------------

struct TestGraph {
  u32 num_dst = 0, num_src = 0;
  std::vector<u32> offsets{0}, src, dst, t_offsets, t_edges;
  u32 num_edges() const { return static_cast<u32>(src.size()); }
  GraphView view() const {
    return {num_dst,     num_src,    num_edges(),      offsets.data(),
            src.data(),  dst.data(), t_offsets.data(), t_edges.data()};
  }
  void finish() {
    t_offsets.assign(num_src + 1, 0);
    t_edges.assign(num_edges(), 0);
    build_transpose(num_src, num_edges(), src.data(), t_offsets.data(), t_edges.data());
  }
};

TestGraph graph_from_lists(u32 num_src, const std::vector<std::vector<u32>>& in_edges) {
  TestGraph g;
  g.num_src = num_src;
  g.num_dst = static_cast<u32>(in_edges.size());
  for (u32 i = 0; i < g.num_dst; ++i) {
    for (u32 s : in_edges[i]) {
      g.src.push_back(s);
      g.dst.push_back(i);
    }
    g.offsets.push_back(g.num_edges());
  }
  g.finish();
  return g;
}

// Destination 0 has a repeated source (the same edge twice) and 1 and 4 no in-edges; sources 5–7 have no
// out-edges; the node sets differ in size. For the weighted mean, destination 5's weights are all 0.
TestGraph small_graph() { return graph_from_lists(8, {{2, 2, 0}, {}, {4}, {1, 3, 4, 0}, {}, {3, 3}}); }

// Every third destination without in-edges, the others 1..max_degree edges drawn with repetition from the
// first used_src sources (the rest have no out-edges).
TestGraph random_graph(u32 num_dst, u32 num_src, u32 used_src, u32 max_degree, unsigned seed) {
  TestGraph g;
  g.num_dst = num_dst;
  g.num_src = num_src;
  std::mt19937 rng(seed);
  std::uniform_int_distribution<u32> degree(1, max_degree), from(0, used_src - 1);
  for (u32 i = 0; i < num_dst; ++i) {
    const u32 d = i % 3 == 1 ? 0 : degree(rng);
    for (u32 k = 0; k < d; ++k) {
      g.src.push_back(from(rng));
      g.dst.push_back(i);
    }
    g.offsets.push_back(g.num_edges());
  }
  g.finish();
  return g;
}

// Positive kernel weights; the edges into `zero_node` (if any) weigh 0.
std::vector<double> edge_weights(const TestGraph& g, unsigned seed, u32 zero_node = ~0u) {
  std::vector<double> w = random_values(g.num_edges(), seed, 0.2, 1.5);
  for (u32 e = 0; e < g.num_edges(); ++e)
    if (g.dst[e] == zero_node) w[e] = 0.0;
  return w;
}

// ----- reference loops ---------------------------------------------------------------------------------

std::vector<double> ref_linear(const std::vector<double>& x, const std::vector<double>& w, const double* b, u32 n,
                               u32 in, u32 out) {
  std::vector<double> y(std::size_t{n} * out);
  for (u32 r = 0; r < n; ++r)
    for (u32 o = 0; o < out; ++o) {
      double s = b ? b[o] : 0.0;
      for (u32 k = 0; k < in; ++k) s += x[std::size_t{r} * in + k] * w[std::size_t{o} * in + k];
      y[std::size_t{r} * out + o] = s;
    }
  return y;
}

void ref_weighted_mean(const TestGraph& g, const std::vector<double>& w, const std::vector<double>& x, u32 c,
                       std::vector<double>& m, std::vector<double>& wsum) {
  m.assign(std::size_t{g.num_dst} * c, 0.0);
  wsum.assign(g.num_dst, 0.0);
  for (u32 i = 0; i < g.num_dst; ++i) {
    for (u32 e = g.offsets[i]; e < g.offsets[i + 1]; ++e) wsum[i] += w[e];
    if (wsum[i] == 0.0) continue;
    for (u32 e = g.offsets[i]; e < g.offsets[i + 1]; ++e)
      for (u32 k = 0; k < c; ++k) m[std::size_t{i} * c + k] += w[e] * x[std::size_t{g.src[e]} * c + k] / wsum[i];
  }
}

// ----- CPU: gradients against finite differences ------------------------------------------------------

TEST(NnOps, LinearGradientsMatchFiniteDifferences) {
  Context ctx(Backend::cpu);
  struct Shape {
    u32 n, in, out;
    bool bias;
  };
  for (const Shape s : {Shape{5, 4, 3, true}, Shape{1, 1, 1, true}, Shape{7, 2, 6, false}, Shape{3, 9, 1, true}}) {
    SCOPED_TRACE(::testing::Message() << s.n << " rows, " << s.in << " -> " << s.out);
    std::vector<double> x = random_values(std::size_t{s.n} * s.in, 1), w = random_values(std::size_t{s.out} * s.in, 2),
                        b = random_values(s.out, 3), r = random_values(std::size_t{s.n} * s.out, 4);
    const auto loss = [&] {
      std::vector<double> y(std::size_t{s.n} * s.out);
      linear_forward<double>(ctx, cv(x, s.n, s.in), cv(w, s.out, s.in), s.bias ? b.data() : nullptr, mv(y, s.n, s.out));
      return dot(r, y);
    };
    std::vector<double> dx(x.size()), dw(w.size(), 0.0), db(b.size(), 0.0);
    linear_backward<double>(ctx, cv(x, s.n, s.in), cv(w, s.out, s.in), cv(r, s.n, s.out), mv(dx, s.n, s.in),
                            mv(dw, s.out, s.in), s.bias ? db.data() : nullptr);
    check_gradient("dx", x, dx, loss);
    check_gradient("dw", w, dw, loss);
    if (s.bias) check_gradient("db", b, db, loss);
  }
}

TEST(NnOps, Linear2GradientsMatchFiniteDifferences) {
  Context ctx(Backend::cpu);
  struct Shape {
    u32 n, ca, cb, out;
  };
  for (const Shape s : {Shape{5, 3, 4, 2}, Shape{2, 1, 1, 3}, Shape{4, 5, 1, 1}}) {
    SCOPED_TRACE(::testing::Message() << s.n << " rows, " << s.ca << "+" << s.cb << " -> " << s.out);
    const u32 in = s.ca + s.cb;
    std::vector<double> a = random_values(std::size_t{s.n} * s.ca, 11), b = random_values(std::size_t{s.n} * s.cb, 12),
                        w = random_values(std::size_t{s.out} * in, 13), bias = random_values(s.out, 14),
                        r = random_values(std::size_t{s.n} * s.out, 15);
    const auto loss = [&] {
      std::vector<double> y(std::size_t{s.n} * s.out);
      linear2_forward<double>(ctx, cv(a, s.n, s.ca), cv(b, s.n, s.cb), cv(w, s.out, in), bias.data(), mv(y, s.n, s.out));
      return dot(r, y);
    };
    std::vector<double> da(a.size()), db(b.size()), dw(w.size(), 0.0), dbias(s.out, 0.0);
    linear2_backward<double>(ctx, cv(a, s.n, s.ca), cv(b, s.n, s.cb), cv(w, s.out, in), cv(r, s.n, s.out),
                             mv(da, s.n, s.ca), mv(db, s.n, s.cb), mv(dw, s.out, in), dbias.data());
    check_gradient("da", a, da, loss);
    check_gradient("db", b, db, loss);
    check_gradient("dw", w, dw, loss);
    check_gradient("dbias", bias, dbias, loss);
  }
}

TEST(NnOps, ReluGradientMatchesFiniteDifferences) {
  Context ctx(Backend::cpu);
  const u32 n = 6, c = 5;
  std::vector<double> x = away_from_zero(n * c, 21), r = random_values(n * c, 22);
  const auto loss = [&] {
    std::vector<double> y(x.size());
    relu_forward<double>(ctx, cv(x, n, c), mv(y, n, c));
    return dot(r, y);
  };
  std::vector<double> y(x.size()), dx(x.size());
  relu_forward<double>(ctx, cv(x, n, c), mv(y, n, c));
  relu_backward<double>(ctx, cv(y, n, c), cv(r, n, c), mv(dx, n, c));
  check_gradient("dx", x, dx, loss);
}

TEST(NnOps, WeightedMeanGradientMatchesFiniteDifferences) {
  Context ctx(Backend::cpu);
  struct Case {
    TestGraph g;
    u32 c, zero_node;
  };
  for (const Case& k : {Case{small_graph(), 3, 5}, Case{random_graph(9, 13, 10, 5, 31), 2, 3}}) {
    const TestGraph& g = k.g;
    const std::vector<double> w = edge_weights(g, 32, k.zero_node);
    std::vector<double> x = random_values(std::size_t{g.num_src} * k.c, 33), r = random_values(std::size_t{g.num_dst} * k.c, 34);
    std::vector<double> m(std::size_t{g.num_dst} * k.c), wsum(g.num_dst);
    const auto loss = [&] {
      weighted_mean_forward<double>(ctx, g.view(), w.data(), cv(x, g.num_src, k.c), mv(m, g.num_dst, k.c), wsum.data());
      return dot(r, m);
    };
    loss();
    std::vector<double> dx(x.size(), 0.0);
    weighted_mean_backward<double>(ctx, g.view(), w.data(), wsum.data(), cv(r, g.num_dst, k.c), mv(dx, g.num_src, k.c));
    check_gradient("dx", x, dx, loss);
  }
}

TEST(NnOps, GatherAndSegmentSumGradientsMatchFiniteDifferences) {
  Context ctx(Backend::cpu);
  for (const TestGraph& g : {small_graph(), random_graph(10, 7, 5, 4, 41)}) {
    const u32 c = 3, ne = g.num_edges();
    {
      std::vector<double> x = random_values(std::size_t{g.num_src} * c, 42), r = random_values(std::size_t{ne} * c, 43);
      const auto loss = [&] {
        std::vector<double> y(std::size_t{ne} * c);
        gather_src_forward<double>(ctx, g.view(), cv(x, g.num_src, c), mv(y, ne, c));
        return dot(r, y);
      };
      std::vector<double> dx(x.size(), 0.0);
      gather_src_backward<double>(ctx, g.view(), cv(r, ne, c), mv(dx, g.num_src, c));
      check_gradient("gather dx", x, dx, loss);
    }
    {
      std::vector<double> x = random_values(std::size_t{ne} * c, 44), r = random_values(std::size_t{g.num_dst} * c, 45);
      const auto loss = [&] {
        std::vector<double> y(std::size_t{g.num_dst} * c);
        segment_sum_forward<double>(ctx, g.view(), cv(x, ne, c), mv(y, g.num_dst, c));
        return dot(r, y);
      };
      std::vector<double> dx(x.size());
      segment_sum_backward<double>(ctx, g.view(), cv(r, g.num_dst, c), mv(dx, ne, c));
      check_gradient("segment dx", x, dx, loss);
    }
    {  // with per-edge weights
      const std::vector<double> w = edge_weights(g, 46, 2);
      std::vector<double> x = random_values(std::size_t{ne} * c, 47), r = random_values(std::size_t{g.num_dst} * c, 48);
      const auto loss = [&] {
        std::vector<double> y(std::size_t{g.num_dst} * c);
        segment_sum_forward<double>(ctx, g.view(), cv(x, ne, c), mv(y, g.num_dst, c), w.data());
        return dot(r, y);
      };
      std::vector<double> dx(x.size());
      segment_sum_backward<double>(ctx, g.view(), cv(r, g.num_dst, c), mv(dx, ne, c), w.data());
      check_gradient("weighted segment dx", x, dx, loss);
    }
  }
}

TEST(NnOps, MseGradientMatchesFiniteDifferences) {
  Context ctx(Backend::cpu);
  const u32 n = 7, c = 3;
  const std::vector<std::uint8_t> mask{1, 0, 1, 1, 0, 0, 1};
  for (const std::uint8_t* m : {static_cast<const std::uint8_t*>(nullptr), mask.data()}) {
    std::vector<double> y = random_values(n * c, 51), t = random_values(n * c, 52);
    const auto loss = [&] {
      double l = 0.0;
      mse_loss<double>(ctx, cv(y, n, c), cv(t, n, c), m, MatrixView<double>{nullptr, n, c}, &l);
      return l;
    };
    std::vector<double> dy(y.size());
    double l = 0.0;
    mse_loss<double>(ctx, cv(y, n, c), cv(t, n, c), m, mv(dy, n, c), &l);
    check_gradient(m ? "dy (masked)" : "dy", y, dy, loss);
  }
}

// ----- CPU: forwards against reference loops ----------------------------------------------------------

TEST(NnOps, LinearForwardMatchesNaiveLoop) {
  Context ctx(Backend::cpu);
  struct Shape {
    u32 n, in, out;
  };
  for (const Shape s : {Shape{1, 1, 1}, Shape{5, 3, 7}, Shape{33, 65, 5}, Shape{4, 0, 3}, Shape{0, 3, 2}}) {
    SCOPED_TRACE(::testing::Message() << s.n << " rows, " << s.in << " -> " << s.out);
    const std::vector<double> x = float_exact(random_values(std::size_t{s.n} * s.in, 61)),
                              w = float_exact(random_values(std::size_t{s.out} * s.in, 62)),
                              b = float_exact(random_values(s.out, 63));
    for (const bool bias : {true, false}) {
      const std::vector<double> ref = ref_linear(x, w, bias ? b.data() : nullptr, s.n, s.in, s.out);
      std::vector<double> y(ref.size(), std::nan(""));
      linear_forward<double>(ctx, cv(x, s.n, s.in), cv(w, s.out, s.in), bias ? b.data() : nullptr, mv(y, s.n, s.out));
      for (std::size_t i = 0; i < y.size(); ++i) EXPECT_NEAR(y[i], ref[i], 1e-13) << i;
      const std::vector<float> xf = cast<float>(x), wf = cast<float>(w), bf = cast<float>(b);
      std::vector<float> yf(ref.size());
      linear_forward<float>(ctx, cv(xf, s.n, s.in), cv(wf, s.out, s.in), bias ? bf.data() : nullptr, mv(yf, s.n, s.out));
      for (std::size_t i = 0; i < y.size(); ++i) EXPECT_NEAR(yf[i], ref[i], 1e-5) << i;
    }
  }
}

// A dense layer with its ReLU, or its residual, or both folded in equals the layer followed by
// relu_forward and then add, to the last bit, for the plain and the two-input layer and every tile
// shape of the GPU kernel (outputs 3 to 128). relu and residual pick what is folded.
void expect_epilogue_folded(Context& ctx, bool relu, bool residual) {
  const u32 n = 1031, ca = 37, cb = 11;
  for (const u32 out : {3u, 16u, 32u, 64u, 128u}) {
    SCOPED_TRACE(::testing::Message() << out << " outputs, relu " << relu << ", residual " << residual);
    const u32 in = ca + cb;
    const std::vector<float> a = cast<float>(random_values(n * ca, 81 + out)), b = cast<float>(random_values(n * cb, 82)),
                             w = cast<float>(random_values(out * in, 83)), bias = cast<float>(random_values(out, 84)),
                             r = cast<float>(random_values(std::size_t{n} * out, 85));
    const Buffer<float> a_d = Buffer<float>::from_host(a, ctx.space()), b_d = Buffer<float>::from_host(b, ctx.space()),
                        w_d = Buffer<float>::from_host(w, ctx.space()), bias_d = Buffer<float>::from_host(bias, ctx.space()),
                        r_d = Buffer<float>::from_host(r, ctx.space());
    Buffer<float> y(std::size_t{n} * out, ctx.space()), y_folded(std::size_t{n} * out, ctx.space());
    const MatrixView<const float> rv = residual ? MatrixView<const float>{r_d.data(), n, out} : MatrixView<const float>{};
    for (const bool two : {false, true}) {
      const MatrixView<const float> wv{w_d.data(), out, two ? in : ca};
      std::vector<float> wa;  // the plain layer takes the first ca columns of w as its own matrix
      Buffer<float> wa_d(ctx.space());
      if (!two) {
        for (u32 o = 0; o < out; ++o) wa.insert(wa.end(), w.begin() + o * in, w.begin() + o * in + ca);
        wa_d = Buffer<float>::from_host(wa, ctx.space());
      }
      const MatrixView<const float> wp = two ? wv : MatrixView<const float>{wa_d.data(), out, ca};
      const MatrixView<const float> av{a_d.data(), n, ca}, bv{b_d.data(), n, cb};
      const MatrixView<float> yv{y.data(), n, out}, yf{y_folded.data(), n, out};
      if (two) {
        linear2_forward<float>(ctx, av, bv, wp, bias_d.data(), yv);
        linear2_forward<float>(ctx, av, bv, wp, bias_d.data(), yf, relu, rv);
      } else {
        linear_forward<float>(ctx, av, wp, bias_d.data(), yv);
        linear_forward<float>(ctx, av, wp, bias_d.data(), yf, relu, rv);
      }
      const MatrixView<const float> yc{y.data(), n, out};
      if (relu) relu_forward<float>(ctx, yc, yv);
      if (residual) add<float>(ctx, rv, yc, yv);  // h + u, as the residual networks added it
      ctx.synchronize();
      const std::vector<float> ref = y.to_host(), got = y_folded.to_host();
      expect_bitwise(got, ref, two ? "linear2, folded" : "linear, folded");
      if (relu && !residual) EXPECT_GT(std::count(got.begin(), got.end(), 0.f), 0) << "no output was clipped";
    }
  }
}

TEST(NnOps, ReluFoldedIntoTheLayerIsTheLayerThenRelu) {
  Context cpu(Backend::cpu);
  expect_epilogue_folded(cpu, true, false);
}

TEST(NnOps, ResidualFoldedIntoTheLayerIsTheLayerThenAdd) {
  Context cpu(Backend::cpu);
  expect_epilogue_folded(cpu, false, true);
  expect_epilogue_folded(cpu, true, true);
}

// The two-input layer is the dense layer on [a | b], to the last bit (the same order of summation).
TEST(NnOps, Linear2MatchesLinearOnConcatenation) {
  Context ctx(Backend::cpu);
  const u32 n = 9, ca = 4, cb = 3, out = 5, in = ca + cb;
  const std::vector<double> a = random_values(n * ca, 71), b = random_values(n * cb, 72), w = random_values(out * in, 73),
                            bias = random_values(out, 74), dy = random_values(n * out, 75);
  std::vector<double> x(n * in);
  for (u32 r = 0; r < n; ++r) {
    std::copy_n(a.begin() + r * ca, ca, x.begin() + r * in);
    std::copy_n(b.begin() + r * cb, cb, x.begin() + r * in + ca);
  }
  std::vector<double> y1(n * out), y2(n * out);
  linear_forward<double>(ctx, cv(x, n, in), cv(w, out, in), bias.data(), mv(y1, n, out));
  linear2_forward<double>(ctx, cv(a, n, ca), cv(b, n, cb), cv(w, out, in), bias.data(), mv(y2, n, out));
  expect_bitwise(y1, y2, "y");

  std::vector<double> dx(n * in), dw1(out * in, 0.0), db1(out, 0.0), da(n * ca), db(n * cb), dw2(out * in, 0.0),
      db2(out, 0.0);
  linear_backward<double>(ctx, cv(x, n, in), cv(w, out, in), cv(dy, n, out), mv(dx, n, in), mv(dw1, out, in), db1.data());
  linear2_backward<double>(ctx, cv(a, n, ca), cv(b, n, cb), cv(w, out, in), cv(dy, n, out), mv(da, n, ca), mv(db, n, cb),
                           mv(dw2, out, in), db2.data());
  expect_bitwise(dw1, dw2, "dw");
  expect_bitwise(db1, db2, "dbias");
  for (u32 r = 0; r < n; ++r) {
    for (u32 k = 0; k < ca; ++k) EXPECT_EQ(da[r * ca + k], dx[r * in + k]);
    for (u32 k = 0; k < cb; ++k) EXPECT_EQ(db[r * cb + k], dx[r * in + ca + k]);
  }
}

TEST(NnOps, GraphForwardsMatchReferenceLoops) {
  Context ctx(Backend::cpu);
  for (const TestGraph& g : {small_graph(), random_graph(50, 70, 40, 9, 81)}) {
    const u32 c = 4, ne = g.num_edges();
    const std::vector<double> w = edge_weights(g, 82, 5), x = random_values(std::size_t{g.num_src} * c, 83),
                              xe = random_values(std::size_t{ne} * c, 84);
    std::vector<double> m_ref, wsum_ref;
    ref_weighted_mean(g, w, x, c, m_ref, wsum_ref);
    std::vector<double> m(m_ref.size(), std::nan("")), wsum(g.num_dst, std::nan(""));
    weighted_mean_forward<double>(ctx, g.view(), w.data(), cv(x, g.num_src, c), mv(m, g.num_dst, c), wsum.data());
    for (std::size_t i = 0; i < m.size(); ++i) EXPECT_NEAR(m[i], m_ref[i], 1e-14) << i;
    for (u32 i = 0; i < g.num_dst; ++i) {
      EXPECT_NEAR(wsum[i], wsum_ref[i], 1e-14) << i;
      if (g.offsets[i] == g.offsets[i + 1] || wsum_ref[i] == 0.0) {
        EXPECT_EQ(wsum[i], 0.0) << "node " << i << " without (weighted) neighbours";
        for (u32 k = 0; k < c; ++k) EXPECT_EQ(m[std::size_t{i} * c + k], 0.0);
      }
    }

    std::vector<double> y(std::size_t{ne} * c, std::nan(""));
    gather_src_forward<double>(ctx, g.view(), cv(x, g.num_src, c), mv(y, ne, c));
    for (u32 e = 0; e < ne; ++e)
      for (u32 k = 0; k < c; ++k) EXPECT_EQ(y[std::size_t{e} * c + k], x[std::size_t{g.src[e]} * c + k]);

    std::vector<double> s(std::size_t{g.num_dst} * c, std::nan("")), s_ref(s.size(), 0.0);
    for (u32 e = 0; e < ne; ++e)
      for (u32 k = 0; k < c; ++k) s_ref[std::size_t{g.dst[e]} * c + k] += xe[std::size_t{e} * c + k];
    segment_sum_forward<double>(ctx, g.view(), cv(xe, ne, c), mv(s, g.num_dst, c));
    for (std::size_t i = 0; i < s.size(); ++i) EXPECT_NEAR(s[i], s_ref[i], 1e-14) << i;

    std::vector<double> ws_ref(s.size(), 0.0);
    for (u32 e = 0; e < ne; ++e)
      for (u32 k = 0; k < c; ++k) ws_ref[std::size_t{g.dst[e]} * c + k] += w[e] * xe[std::size_t{e} * c + k];
    segment_sum_forward<double>(ctx, g.view(), cv(xe, ne, c), mv(s, g.num_dst, c), w.data());
    for (std::size_t i = 0; i < s.size(); ++i) EXPECT_NEAR(s[i], ws_ref[i], 1e-14) << "weighted " << i;
  }
}

// The message functions' edge constants against counts made from the edge list itself.
TEST(NnOps, EdgeWeightsMatchReferenceLoops) {
  Context ctx(Backend::cpu);
  for (const TestGraph& g : {small_graph(), random_graph(50, 70, 40, 9, 85)}) {
    const u32 ne = g.num_edges();
    std::vector<double> in_degree(g.num_dst, 0.0), out_degree(g.num_src, 0.0);
    for (u32 e = 0; e < ne; ++e) {
      in_degree[g.dst[e]] += 1;
      out_degree[g.src[e]] += 1;
    }
    std::vector<double> a(ne, std::nan(""));
    gcn_edge_weights<double>(ctx, g.view(), a.data());
    for (u32 e = 0; e < ne; ++e)
      EXPECT_NEAR(a[e], 1.0 / std::sqrt((in_degree[g.dst[e]] + 1) * (out_degree[g.src[e]] + 1)), 1e-15) << e;

    const std::vector<double> w = edge_weights(g, 86, 5);  // the edges into node 5 weigh 0
    std::vector<double> total(g.num_dst, 0.0);
    for (u32 e = 0; e < ne; ++e) total[g.dst[e]] += w[e];
    std::fill(a.begin(), a.end(), std::nan(""));
    normalise_edge_weights<double>(ctx, g.view(), w.data(), a.data());
    std::vector<double> sum_a(g.num_dst, 0.0);
    for (u32 e = 0; e < ne; ++e) {
      EXPECT_NEAR(a[e], total[g.dst[e]] > 0 ? w[e] / total[g.dst[e]] : 0.0, 1e-15) << e;
      sum_a[g.dst[e]] += a[e];
    }
    for (u32 i = 0; i < g.num_dst; ++i)
      if (total[i] > 0) EXPECT_NEAR(sum_a[i], 1.0, 1e-14) << "the weights into " << i << " sum to 1";
  }
}

TEST(NnOps, ElementwiseOpsAndAliasing) {
  Context ctx(Backend::cpu);
  const u32 n = 4, c = 3;
  const std::vector<double> x = random_values(n * c, 91), b = random_values(n * c, 92), dy = random_values(n * c, 93);
  std::vector<double> y(n * c);
  relu_forward<double>(ctx, cv(x, n, c), mv(y, n, c));
  for (std::size_t i = 0; i < x.size(); ++i) EXPECT_EQ(y[i], std::max(x[i], 0.0));
  std::vector<double> in_place = x;
  relu_forward<double>(ctx, cv(in_place, n, c), mv(in_place, n, c));
  expect_bitwise(in_place, y, "relu in place");

  std::vector<double> dx(n * c), dx_alias = dy;
  relu_backward<double>(ctx, cv(y, n, c), cv(dy, n, c), mv(dx, n, c));
  for (std::size_t i = 0; i < x.size(); ++i) EXPECT_EQ(dx[i], x[i] > 0.0 ? dy[i] : 0.0);
  relu_backward<double>(ctx, cv(y, n, c), cv(dx_alias, n, c), mv(dx_alias, n, c));
  expect_bitwise(dx_alias, dx, "relu backward in place");

  std::vector<double> sum(n * c), sum_alias = x;
  add<double>(ctx, cv(x, n, c), cv(b, n, c), mv(sum, n, c));
  for (std::size_t i = 0; i < x.size(); ++i) EXPECT_EQ(sum[i], x[i] + b[i]);
  add<double>(ctx, cv(sum_alias, n, c), cv(b, n, c), mv(sum_alias, n, c));
  expect_bitwise(sum_alias, sum, "add aliasing a");
  std::vector<double> acc = x;
  add_inplace<double>(ctx, mv(acc, n, c), cv(b, n, c));
  expect_bitwise(acc, sum, "add_inplace");
}

TEST(NnOps, MseLossMatchesReferenceLoop) {
  Context ctx(Backend::cpu);
  const u32 n = 6, c = 2;
  const std::vector<double> y = random_values(n * c, 101), t = random_values(n * c, 102);
  const std::vector<std::uint8_t> mask{0, 1, 1, 0, 1, 0};
  double sum = 0.0, sum_masked = 0.0;
  for (u32 r = 0; r < n; ++r)
    for (u32 k = 0; k < c; ++k) {
      const double d = y[r * c + k] - t[r * c + k];
      sum += d * d;
      if (mask[r]) sum_masked += d * d;
    }
  double loss = -1.0;
  std::vector<double> dy(n * c, std::nan(""));
  mse_loss<double>(ctx, cv(y, n, c), cv(t, n, c), nullptr, mv(dy, n, c), &loss);
  EXPECT_NEAR(loss, sum / (n * c), 1e-15);
  mse_loss<double>(ctx, cv(y, n, c), cv(t, n, c), mask.data(), mv(dy, n, c), &loss);
  EXPECT_NEAR(loss, sum_masked / (3 * c), 1e-15);
  for (u32 r = 0; r < n; ++r)
    for (u32 k = 0; k < c; ++k)
      EXPECT_NEAR(dy[r * c + k], mask[r] ? 2.0 * (y[r * c + k] - t[r * c + k]) / (3 * c) : 0.0, 1e-15);

  // No selected row: L = 0 and dy = 0.
  const std::vector<std::uint8_t> none(n, 0);
  mse_loss<double>(ctx, cv(y, n, c), cv(t, n, c), none.data(), mv(dy, n, c), &loss);
  EXPECT_EQ(loss, 0.0);
  expect_all(dy, 0.0, "dy without selected rows");
}

TEST(NnOps, BuildTransposeListsEdgesBySourceInOrder) {
  const std::vector<u32> src{3, 0, 3, 1, 0, 3};
  std::vector<u32> t_offsets(6), t_edges(src.size());
  build_transpose(5, 6, src.data(), t_offsets.data(), t_edges.data());
  EXPECT_EQ(t_offsets, (std::vector<u32>{0, 2, 3, 3, 6, 6}));
  EXPECT_EQ(t_edges, (std::vector<u32>{1, 4, 3, 0, 2, 5}));
  const std::vector<u32> bad{0, 5};
  std::vector<u32> t_edges2(2);
  EXPECT_THROW(build_transpose(5, 2, bad.data(), t_offsets.data(), t_edges2.data()), Error);
  build_transpose(3, 0, nullptr, t_offsets.data(), nullptr);
  EXPECT_EQ(t_offsets[0], 0u);
  EXPECT_EQ(t_offsets[3], 0u);
}

// Many edges (more than one thread's share) against the counting sort written out serially.
TEST(NnOps, BuildTransposeOfALargeGraphIsTheStableCountingSort) {
  const u32 num_src = 5000, num_edges = 300000;
  std::mt19937 rng(91);
  std::uniform_int_distribution<u32> from(0, num_src - 1);
  std::vector<u32> src(num_edges);
  for (u32& s : src) s = from(rng);
  std::vector<u32> t_offsets(num_src + 1), t_edges(num_edges), ref_offsets(num_src + 1, 0), ref_edges;
  build_transpose(num_src, num_edges, src.data(), t_offsets.data(), t_edges.data());
  std::vector<std::vector<u32>> by_source(num_src);
  for (u32 e = 0; e < num_edges; ++e) by_source[src[e]].push_back(e);
  for (u32 j = 0; j < num_src; ++j) {
    ref_offsets[j + 1] = ref_offsets[j] + static_cast<u32>(by_source[j].size());
    ref_edges.insert(ref_edges.end(), by_source[j].begin(), by_source[j].end());
  }
  EXPECT_EQ(t_offsets, ref_offsets);
  EXPECT_EQ(t_edges, ref_edges);
  src[200000] = num_src;
  EXPECT_THROW(build_transpose(num_src, num_edges, src.data(), t_offsets.data(), t_edges.data()), Error);
}

// ----- CPU: the vector kernels -------------------------------------------------------------------------

// Runs `compute` with every instruction set the CPU kernels are built for (that this CPU has) and
// expects each to give the generic one's results to the last bit.
template <class T>
void expect_same_with_every_isa(const std::string& what, const std::function<std::vector<T>()>& compute) {
  const fgn::detail::cpu::Isa best = fgn::detail::cpu::best_isa();
  fgn::detail::cpu::cap_isa(fgn::detail::cpu::Isa::generic);
  const std::vector<T> generic = compute();
  for (int isa = 1; isa <= static_cast<int>(best); ++isa) {
    fgn::detail::cpu::cap_isa(static_cast<fgn::detail::cpu::Isa>(isa));
    expect_bitwise(compute(), generic, what + " with " + to_string(static_cast<fgn::detail::cpu::Isa>(isa)));
  }
  fgn::detail::cpu::cap_isa(best);
}

// The dense layers give the scalar loop's numbers to the last bit (products and sums rounded one by
// one, the input width summed in increasing order from 0, the bias added last), whatever the
// instruction set; odd widths exercise the partial vectors and tiles.
template <class T>
void check_dense_kernels() {
  Context ctx(Backend::cpu);
  struct Shape {
    u32 n, ca, cb, out;
  };
  for (const Shape s : {Shape{37, 13, 0, 19}, Shape{70, 64, 64, 32}, Shape{9, 5, 0, 64}, Shape{101, 32, 0, 3},
                        Shape{3, 7, 2, 1}, Shape{300, 1, 1, 17}}) {
    SCOPED_TRACE(::testing::Message() << s.n << " rows, " << s.ca << " + " << s.cb << " -> " << s.out);
    const u32 in = s.ca + s.cb;
    const std::vector<T> a = cast<T>(random_values(std::size_t{s.n} * s.ca, 1)),
                         b = cast<T>(random_values(std::size_t{s.n} * s.cb, 2)),
                         w = cast<T>(random_values(std::size_t{s.out} * in, 3)), bias = cast<T>(random_values(s.out, 4)),
                         dy = cast<T>(random_values(std::size_t{s.n} * s.out, 5));
    std::vector<T> ref(std::size_t{s.n} * s.out), ref_da(std::size_t{s.n} * s.ca), ref_db(std::size_t{s.n} * s.cb);
    for (u32 r = 0; r < s.n; ++r) {
      for (u32 o = 0; o < s.out; ++o) {
        T acc = 0;
        for (u32 k = 0; k < s.ca; ++k) acc += a[std::size_t{r} * s.ca + k] * w[std::size_t{o} * in + k];
        for (u32 k = 0; k < s.cb; ++k) acc += b[std::size_t{r} * s.cb + k] * w[std::size_t{o} * in + s.ca + k];
        ref[std::size_t{r} * s.out + o] = acc + bias[o];
      }
      for (u32 k = 0; k < in; ++k) {
        T acc = 0;
        for (u32 o = 0; o < s.out; ++o) acc += dy[std::size_t{r} * s.out + o] * w[std::size_t{o} * in + k];
        (k < s.ca ? ref_da[std::size_t{r} * s.ca + k] : ref_db[std::size_t{r} * s.cb + k - s.ca]) = acc;
      }
    }
    expect_same_with_every_isa<T>("linear2_forward", [&] {
      std::vector<T> y(ref.size());
      linear2_forward<T>(ctx, cv(a, s.n, s.ca), cv(b, s.n, s.cb), cv(w, s.out, in), bias.data(), mv(y, s.n, s.out));
      expect_bitwise(y, ref, "linear2_forward against the scalar loop");
      return y;
    });
    expect_same_with_every_isa<T>("linear2_backward", [&] {
      std::vector<T> da(ref_da.size()), db(ref_db.size());
      linear2_backward<T>(ctx, cv(a, s.n, s.ca), cv(b, s.n, s.cb), cv(w, s.out, in), cv(dy, s.n, s.out),
                          mv(da, s.n, s.ca), mv(db, s.n, s.cb), {}, nullptr);
      expect_bitwise(da, ref_da, "da against the scalar loop");
      expect_bitwise(db, ref_db, "db against the scalar loop");
      da.insert(da.end(), db.begin(), db.end());
      return da;
    });
  }
}

TEST(NnOps, DenseKernelsAreTheScalarLoopWithEveryInstructionSet) {
  check_dense_kernels<float>();
  check_dense_kernels<double>();
}

template <class T>
void check_graph_kernels() {
  Context ctx(Backend::cpu);
  for (const TestGraph& g : {small_graph(), random_graph(700, 500, 480, 30, 85)}) {
    for (const u32 c : {1u, 5u, 37u, 64u, 130u}) {
      SCOPED_TRACE(::testing::Message() << g.num_dst << " rows, " << c << " columns");
      const std::vector<T> w = cast<T>(edge_weights(g, 86, 5)), x = cast<T>(random_values(std::size_t{g.num_src} * c, 87)),
                           xe = cast<T>(random_values(std::size_t{g.num_edges()} * c, 88));
      std::vector<T> ref_m(std::size_t{g.num_dst} * c, T(0)), ref_s(std::size_t{g.num_dst} * c, T(0));
      for (u32 i = 0; i < g.num_dst; ++i) {
        T ws = 0;
        for (u32 e = g.offsets[i]; e < g.offsets[i + 1]; ++e) ws += w[e];
        for (u32 k = 0; k < c; ++k) {
          T acc = 0, sum = 0;
          for (u32 e = g.offsets[i]; e < g.offsets[i + 1]; ++e) {
            acc += w[e] * x[std::size_t{g.src[e]} * c + k];
            sum += xe[std::size_t{e} * c + k];
          }
          ref_m[std::size_t{i} * c + k] = ws == T(0) ? T(0) : acc / ws;
          ref_s[std::size_t{i} * c + k] = sum;
        }
      }
      expect_same_with_every_isa<T>("weighted_mean_forward", [&] {
        std::vector<T> m(ref_m.size()), wsum(g.num_dst);
        weighted_mean_forward<T>(ctx, g.view(), w.data(), cv(x, g.num_src, c), mv(m, g.num_dst, c), wsum.data());
        expect_bitwise(m, ref_m, "weighted mean against the scalar loop");
        return m;
      });
      expect_same_with_every_isa<T>("segment_sum_forward", [&] {
        std::vector<T> y(ref_s.size());
        segment_sum_forward<T>(ctx, g.view(), cv(xe, g.num_edges(), c), mv(y, g.num_dst, c));
        expect_bitwise(y, ref_s, "segment sum against the scalar loop");
        return y;
      });
    }
  }
}

TEST(NnOps, GraphKernelsAreTheScalarLoopWithEveryInstructionSet) {
  check_graph_kernels<float>();
  check_graph_kernels<double>();
}

// ----- CPU: semantics ----------------------------------------------------------------------------------

// Outputs marked += add exactly the fresh result to what was there; = outputs overwrite (here NaN).
TEST(NnOps, BackwardAccumulatesAndOverwritesAsDocumented) {
  Context ctx(Backend::cpu);
  const double nan = std::nan("");
  const u32 n = 6, ca = 3, cb = 2, out = 4, in = ca + cb;
  const std::vector<double> a = random_values(n * ca, 111), b = random_values(n * cb, 112),
                            w = random_values(out * in, 113), dy = random_values(n * out, 114);
  const std::vector<double> dw0 = random_values(out * in, 115), db0 = random_values(out, 116);
  {
    std::vector<double> da_f(n * ca), db_f(n * cb), dw_f(out * in, 0.0), dbias_f(out, 0.0);
    linear2_backward<double>(ctx, cv(a, n, ca), cv(b, n, cb), cv(w, out, in), cv(dy, n, out), mv(da_f, n, ca),
                             mv(db_f, n, cb), mv(dw_f, out, in), dbias_f.data());
    std::vector<double> da(n * ca, nan), db(n * cb, nan), dw = dw0, dbias = db0;
    linear2_backward<double>(ctx, cv(a, n, ca), cv(b, n, cb), cv(w, out, in), cv(dy, n, out), mv(da, n, ca),
                             mv(db, n, cb), mv(dw, out, in), dbias.data());
    expect_bitwise(da, da_f, "da (=)");
    expect_bitwise(db, db_f, "db (=)");
    for (std::size_t i = 0; i < dw.size(); ++i) EXPECT_EQ(dw[i], dw0[i] + dw_f[i]) << "dw (+=) " << i;
    for (u32 o = 0; o < out; ++o) EXPECT_EQ(dbias[o], db0[o] + dbias_f[o]) << "dbias (+=) " << o;

    std::vector<double> dx(n * ca, nan), dw1 = dw0;
    linear_backward<double>(ctx, cv(a, n, ca), cv(w, out, ca), cv(dy, n, out), mv(dx, n, ca), mv(dw1, out, ca), nullptr);
    for (double v : dx) EXPECT_FALSE(std::isnan(v)) << "dx (=)";
  }
  const TestGraph g = random_graph(20, 25, 18, 6, 117);
  const u32 c = 3, ne = g.num_edges();
  const std::vector<double> wt = edge_weights(g, 118), dm = random_values(std::size_t{g.num_dst} * c, 119),
                            dye = random_values(std::size_t{ne} * c, 120), dx0 = random_values(std::size_t{g.num_src} * c, 121);
  std::vector<double> m(std::size_t{g.num_dst} * c), wsum(g.num_dst);
  weighted_mean_forward<double>(ctx, g.view(), wt.data(), cv(random_values(std::size_t{g.num_src} * c, 122), g.num_src, c),
                                mv(m, g.num_dst, c), wsum.data());
  {
    std::vector<double> fresh(dx0.size(), 0.0), dx = dx0;
    weighted_mean_backward<double>(ctx, g.view(), wt.data(), wsum.data(), cv(dm, g.num_dst, c), mv(fresh, g.num_src, c));
    weighted_mean_backward<double>(ctx, g.view(), wt.data(), wsum.data(), cv(dm, g.num_dst, c), mv(dx, g.num_src, c));
    for (std::size_t i = 0; i < dx.size(); ++i) EXPECT_EQ(dx[i], dx0[i] + fresh[i]) << "weighted mean dx (+=) " << i;
  }
  {
    std::vector<double> fresh(dx0.size(), 0.0), dx = dx0;
    gather_src_backward<double>(ctx, g.view(), cv(dye, ne, c), mv(fresh, g.num_src, c));
    gather_src_backward<double>(ctx, g.view(), cv(dye, ne, c), mv(dx, g.num_src, c));
    for (std::size_t i = 0; i < dx.size(); ++i) EXPECT_EQ(dx[i], dx0[i] + fresh[i]) << "gather dx (+=) " << i;
  }
  {
    std::vector<double> dx(std::size_t{ne} * c, nan);
    segment_sum_backward<double>(ctx, g.view(), cv(dm, g.num_dst, c), mv(dx, ne, c));
    for (u32 e = 0; e < ne; ++e)
      for (u32 k = 0; k < c; ++k) EXPECT_EQ(dx[std::size_t{e} * c + k], dm[std::size_t{g.dst[e]} * c + k]);
  }
}

TEST(NnOps, NullOutputsAreSkipped) {
  Context ctx(Backend::cpu);
  const u32 n = 5, in = 3, out = 2;
  const std::vector<double> x = random_values(n * in, 131), w = random_values(out * in, 132), dy = random_values(n * out, 133);
  std::vector<double> dw_all(out * in, 0.0), db_all(out, 0.0), dx_all(n * in);
  linear_backward<double>(ctx, cv(x, n, in), cv(w, out, in), cv(dy, n, out), mv(dx_all, n, in), mv(dw_all, out, in),
                          db_all.data());
  std::vector<double> db_only(out, 0.0);
  linear_backward<double>(ctx, cv(x, n, in), cv(w, out, in), cv(dy, n, out), MatrixView<double>{}, MatrixView<double>{},
                          db_only.data());
  expect_bitwise(db_only, db_all, "db without dx and dw");
  std::vector<double> dw_only(out * in, 0.0);
  linear_backward<double>(ctx, cv(x, n, in), cv(w, out, in), cv(dy, n, out), MatrixView<double>{}, mv(dw_only, out, in),
                          nullptr);
  expect_bitwise(dw_only, dw_all, "dw without dx and db");

  const TestGraph g = small_graph();
  const std::vector<double> wt = edge_weights(g, 134), xs = random_values(std::size_t{g.num_src} * 2, 135);
  std::vector<double> wsum(g.num_dst, -1.0);
  weighted_mean_forward<double>(ctx, g.view(), wt.data(), cv(xs, g.num_src, 2), MatrixView<double>{}, wsum.data());
  for (u32 i = 0; i < g.num_dst; ++i) {
    double s = 0.0;
    for (u32 e = g.offsets[i]; e < g.offsets[i + 1]; ++e) s += wt[e];
    EXPECT_EQ(wsum[i], s);
  }
}

TEST(NnOps, ZeroSizesWriteTheDocumentedOutputs) {
  Context ctx(Backend::cpu);
  // No rows: dy w is empty, dw and db stay as they were (+= 0).
  const std::vector<double> w = random_values(6, 141), empty;
  std::vector<double> dw(6, 1.5), db(2, 2.5), y;
  linear_forward<double>(ctx, cv(empty, 0, 3), cv(w, 2, 3), db.data(), mv(y, 0, 2));
  linear_backward<double>(ctx, cv(empty, 0, 3), cv(w, 2, 3), cv(empty, 0, 2), mv(y, 0, 3), mv(dw, 2, 3), db.data());
  expect_all(dw, 1.5, "dw");
  expect_all(db, 2.5, "db");
  // No input columns: y = bias, db = Σ dy.
  const std::vector<double> bias{0.5, -0.25}, dy{1.0, 2.0, 3.0, 4.0};
  std::vector<double> y2(4, std::nan("")), db2(2, 0.0);
  linear_forward<double>(ctx, cv(empty, 2, 0), cv(empty, 2, 0), bias.data(), mv(y2, 2, 2));
  EXPECT_EQ(y2, (std::vector<double>{0.5, -0.25, 0.5, -0.25}));
  linear_backward<double>(ctx, cv(empty, 2, 0), cv(empty, 2, 0), cv(dy, 2, 2), MatrixView<double>{nullptr, 2, 0},
                          MatrixView<double>{nullptr, 2, 0}, db2.data());
  EXPECT_EQ(db2, (std::vector<double>{4.0, 6.0}));

  // A graph without edges: m = 0, wsum = 0, segment sums 0, gradients to sources unchanged (+= 0).
  const TestGraph g = graph_from_lists(4, {{}, {}, {}});
  const std::vector<double> x = random_values(8, 142);
  std::vector<double> m(6, std::nan("")), wsum(3, std::nan("")), s(6, std::nan("")), dx(8, 1.0), ye;
  weighted_mean_forward<double>(ctx, g.view(), nullptr, cv(x, 4, 2), mv(m, 3, 2), wsum.data());
  expect_all(m, 0.0, "m");
  expect_all(wsum, 0.0, "wsum");
  segment_sum_forward<double>(ctx, g.view(), cv(empty, 0, 2), mv(s, 3, 2));
  expect_all(s, 0.0, "segment sum");
  weighted_mean_backward<double>(ctx, g.view(), nullptr, wsum.data(), cv(m, 3, 2), mv(dx, 4, 2));
  gather_src_backward<double>(ctx, g.view(), cv(empty, 0, 2), mv(dx, 4, 2));
  expect_all(dx, 1.0, "dx");
  gather_src_forward<double>(ctx, g.view(), cv(x, 4, 2), mv(ye, 0, 2));
  segment_sum_backward<double>(ctx, g.view(), cv(m, 3, 2), mv(ye, 0, 2));

  double loss = -1.0;
  mse_loss<double>(ctx, cv(empty, 0, 3), cv(empty, 0, 3), nullptr, mv(ye, 0, 3), &loss);
  EXPECT_EQ(loss, 0.0);
}

TEST(NnOps, ShapeMismatchesThrow) {
  Context ctx(Backend::cpu);
  std::vector<double> buf(1000, 0.5);
  double* p = buf.data();
  const auto m = [&](u32 r, u32 c) { return MatrixView<double>{p, r, c}; };
  const auto c = [&](u32 r, u32 cc) { return MatrixView<const double>{p, r, cc}; };
  EXPECT_THROW(linear_forward<double>(ctx, c(4, 3), c(2, 4), nullptr, m(4, 2)), Error);  // x.cols != w.cols
  EXPECT_THROW(linear_forward<double>(ctx, c(4, 3), c(2, 3), nullptr, m(5, 2)), Error);  // y rows
  EXPECT_THROW(linear_forward<double>(ctx, c(4, 3), c(2, 3), nullptr, m(4, 3)), Error);  // y cols
  EXPECT_THROW(linear_backward<double>(ctx, c(4, 3), c(2, 3), c(4, 3), m(4, 3), m(2, 3), p), Error);  // dy
  EXPECT_THROW(linear_backward<double>(ctx, c(4, 3), c(2, 3), c(4, 2), m(4, 2), m(2, 3), p), Error);  // dx
  EXPECT_THROW(linear_backward<double>(ctx, c(4, 3), c(2, 3), c(4, 2), m(4, 3), m(3, 2), p), Error);  // dw
  EXPECT_THROW(linear2_forward<double>(ctx, c(4, 2), c(5, 1), c(2, 3), nullptr, m(4, 2)), Error);     // a, b rows
  EXPECT_THROW(linear2_forward<double>(ctx, c(4, 2), c(4, 2), c(2, 3), nullptr, m(4, 2)), Error);     // w cols
  EXPECT_THROW(linear2_backward<double>(ctx, c(4, 2), c(4, 1), c(2, 3), c(4, 2), m(4, 1), m(4, 1), m(2, 3), p), Error);
  EXPECT_THROW(relu_forward<double>(ctx, c(4, 3), m(3, 4)), Error);
  EXPECT_THROW(relu_backward<double>(ctx, c(4, 3), c(4, 2), m(4, 3)), Error);
  EXPECT_THROW(add<double>(ctx, c(4, 3), c(4, 2), m(4, 3)), Error);
  EXPECT_THROW(add_inplace<double>(ctx, m(4, 3), c(3, 3)), Error);
  EXPECT_THROW(linear_forward<double>(ctx, MatrixView<const double>{nullptr, 4, 3}, c(2, 3), nullptr, m(4, 2)), Error);

  const TestGraph g = small_graph();  // 6 destinations, 8 sources, 10 edges
  const GraphView gv = g.view();
  EXPECT_THROW(weighted_mean_forward<double>(ctx, gv, p, c(6, 2), m(6, 2), p), Error);      // x rows != num_src
  EXPECT_THROW(weighted_mean_forward<double>(ctx, gv, p, c(8, 2), m(6, 3), p), Error);      // m cols
  EXPECT_THROW(weighted_mean_forward<double>(ctx, gv, nullptr, c(8, 2), m(6, 2), p), Error);  // no weights
  EXPECT_THROW(weighted_mean_backward<double>(ctx, gv, p, p, c(6, 2), m(6, 2)), Error);     // dx rows
  EXPECT_THROW(gather_src_forward<double>(ctx, gv, c(8, 2), m(9, 2)), Error);
  EXPECT_THROW(gather_src_backward<double>(ctx, gv, c(10, 2), m(8, 3)), Error);
  EXPECT_THROW(segment_sum_forward<double>(ctx, gv, c(9, 2), m(6, 2)), Error);
  EXPECT_THROW(segment_sum_backward<double>(ctx, gv, c(6, 2), m(10, 1)), Error);
  GraphView no_transpose = gv;
  no_transpose.t_offsets = nullptr;
  EXPECT_THROW(gather_src_backward<double>(ctx, no_transpose, c(10, 2), m(8, 2)), Error);
  EXPECT_THROW(mse_loss<double>(ctx, c(4, 3), c(4, 2), nullptr, m(4, 3), nullptr), Error);
  EXPECT_THROW(mse_loss<double>(ctx, c(4, 3), c(4, 3), nullptr, m(3, 3), nullptr), Error);

  // The message names the operation and the shapes.
  try {
    linear_forward<double>(ctx, c(4, 3), c(2, 4), nullptr, m(4, 2));
    FAIL() << "no exception";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("linear_forward"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("4x3"), std::string::npos) << e.what();
  }
}

// Two steps by hand (β1 = 0.9, β2 = 0.999, lr = 0.1, ε = 1e-8):
//  p = 1, g = 0.5 then −1: step 1: m = 0.05, v = 0.00025, m̂ = 0.5, v̂ = 0.25, p = 1 − 0.1·0.5/(0.5 + ε)
//    = 0.900000002; step 2: m = 0.9·0.05 − 0.1 = −0.055, v = 0.999·0.00025 + 0.001 = 0.00124975,
//    m̂ = −0.055/0.19, v̂ = 0.00124975/0.001999, p = 0.900000002 − 0.1·m̂/(√v̂ + ε) = 0.93661035424.
//  p = −2, g = 2 twice: m̂ = 2, v̂ = 4 at both steps, so p moves by 0.1·2/(2 + ε) each: −2.0999999995, −2.199999999.
//  p = 0.25, g = 0: m = v = 0, p stays.
TEST(NnOps, AdamMatchesHandComputedTwoSteps) {
  Context ctx(Backend::cpu);
  std::vector<float> p{1.f, -2.f, 0.25f}, m(3, 0.f), v(3, 0.f);
  const std::vector<float> g1{0.5f, 2.f, 0.f}, g2{-1.f, 2.f, 0.f};
  adam_step(ctx, p.data(), g1.data(), m.data(), v.data(), 3, 0.1f, 0.9f, 0.999f, 1e-8f, 1);
  EXPECT_NEAR(p[0], 0.900000002, 1e-6);
  EXPECT_NEAR(p[1], -2.0999999995, 1e-6);
  EXPECT_EQ(p[2], 0.25f);
  // The moments carry the rounding of the betas to float (1 − 0.999f is 1.3e-5 away from 0.001, relative),
  // which the bias corrections, computed from the same floats, cancel in the step.
  EXPECT_NEAR(m[0], 0.05, 0.05 * 2e-5);
  EXPECT_NEAR(v[0], 0.00025, 0.00025 * 2e-5);
  adam_step(ctx, p.data(), g2.data(), m.data(), v.data(), 3, 0.1f, 0.9f, 0.999f, 1e-8f, 2);
  EXPECT_NEAR(p[0], 0.93661035424, 1e-6);
  EXPECT_NEAR(p[1], -2.199999999, 1e-6);
  EXPECT_EQ(p[2], 0.25f);
  EXPECT_NEAR(m[0], -0.055, 0.055 * 2e-5);
  EXPECT_NEAR(v[0], 0.00124975, 0.00124975 * 2e-5);
  EXPECT_NEAR(m[1], 0.38, 0.38 * 2e-5);
  EXPECT_NEAR(v[1], 0.007996, 0.007996 * 2e-5);
  EXPECT_THROW(adam_step(ctx, p.data(), g2.data(), m.data(), v.data(), 3, 0.1f, 0.9f, 0.999f, 1e-8f, 0), Error);
  adam_step(ctx, nullptr, nullptr, nullptr, nullptr, 0, 0.1f, 0.9f, 0.999f, 1e-8f, 1);
}

// ----- CUDA ------------------------------------------------------------------------------------------------

template <class T>
Buffer<T> to_device(const std::vector<T>& v) {
  return Buffer<T>::from_host(v.data(), v.size(), MemorySpace::device);
}

template <class T>
Buffer<T> device_filled(std::size_t n, T value) {
  return to_device(std::vector<T>(n, value));
}

struct DeviceGraph {
  Buffer<u32> offsets, src, dst, t_offsets, t_edges;
  GraphView g;
  explicit DeviceGraph(const TestGraph& h)
      : offsets(to_device(h.offsets)),
        src(to_device(h.src)),
        dst(to_device(h.dst)),
        t_offsets(to_device(h.t_offsets)),
        t_edges(to_device(h.t_edges)),
        g{h.num_dst,    h.num_src,    h.num_edges(),      offsets.data(),
          src.data(),   dst.data(),   t_offsets.data(),   t_edges.data()} {}
};

// Float against float: |gpu − cpu| ≤ tol · bound elementwise, where bound is the same sum over the
// magnitudes of its terms (computed in double). Float rounding in a sum of products is bounded by a
// small multiple of eps · Σ|terms|, whatever the order of summation, so this holds for any cancellation;
// with eps = 6e-8 and sums of at most a few hundred terms in sequence (chunks of rows for dW), the
// expected error is around 1e-6 · bound, and tol = 1e-5 leaves a margin for the worst of many elements.
constexpr double float_tol = 1e-5;

void expect_bounded(const std::vector<float>& gpu, const std::vector<float>& cpu, const std::vector<double>& bound,
                    const std::string& what) {
  ASSERT_EQ(gpu.size(), cpu.size()) << what;
  ASSERT_EQ(gpu.size(), bound.size()) << what;
  std::size_t bad = 0;
  for (std::size_t i = 0; i < gpu.size(); ++i) {
    const double err = std::abs(static_cast<double>(gpu[i]) - static_cast<double>(cpu[i]));
    if (!(err <= float_tol * bound[i])) {
      if (bad < 5)
        ADD_FAILURE() << what << "[" << i << "]: gpu " << gpu[i] << ", cpu " << cpu[i] << ", bound " << bound[i];
      ++bad;
    }
  }
  EXPECT_EQ(bad, 0u) << what << ": elements out of tolerance";
}

TEST(NnOpsCuda, DoublePrecisionIsRejected) {
  FGN_REQUIRE_CUDA();
  Context ctx(Backend::cuda);
  const MatrixView<const double> c{nullptr, 0, 0};
  const MatrixView<double> m{nullptr, 0, 0};
  const GraphView g;
  const auto expect_named = [](const std::function<void()>& f, const char* op) {
    try {
      f();
      ADD_FAILURE() << op << ": no exception";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(op), std::string::npos) << e.what();
    }
  };
  expect_named([&] { linear_forward<double>(ctx, c, c, nullptr, m); }, "linear_forward");
  expect_named([&] { linear_backward<double>(ctx, c, c, c, m, m, nullptr); }, "linear_backward");
  expect_named([&] { linear2_forward<double>(ctx, c, c, c, nullptr, m); }, "linear2_forward");
  expect_named([&] { linear2_backward<double>(ctx, c, c, c, c, m, m, m, nullptr); }, "linear2_backward");
  expect_named([&] { relu_forward<double>(ctx, c, m); }, "relu_forward");
  expect_named([&] { relu_backward<double>(ctx, c, c, m); }, "relu_backward");
  expect_named([&] { add<double>(ctx, c, c, m); }, "add");
  expect_named([&] { add_inplace<double>(ctx, m, c); }, "add_inplace");
  expect_named([&] { weighted_mean_forward<double>(ctx, g, nullptr, c, m, nullptr); }, "weighted_mean_forward");
  expect_named([&] { weighted_mean_backward<double>(ctx, g, nullptr, nullptr, c, m); }, "weighted_mean_backward");
  expect_named([&] { gather_src_forward<double>(ctx, g, c, m); }, "gather_src_forward");
  expect_named([&] { gather_src_backward<double>(ctx, g, c, m); }, "gather_src_backward");
  expect_named([&] { segment_sum_forward<double>(ctx, g, c, m); }, "segment_sum_forward");
  expect_named([&] { segment_sum_backward<double>(ctx, g, c, m); }, "segment_sum_backward");
  expect_named([&] { mse_loss<double>(ctx, c, c, nullptr, m, nullptr); }, "mse_loss");
}

// One dense layer (optionally two-input) on both backends: forward, dx (or da, db), dw, db.
void compare_linear(Context& gpu, u32 n, u32 ca, u32 cb, u32 out, bool bias, unsigned seed) {
  SCOPED_TRACE(::testing::Message() << n << " rows, " << ca << "+" << cb << " -> " << out << (bias ? "" : ", no bias"));
  Context cpu(Backend::cpu);
  const u32 in = ca + cb;
  const bool two = cb > 0;
  const std::vector<float> a = cast<float>(random_values(std::size_t{n} * ca, seed)),
                           b = cast<float>(random_values(std::size_t{n} * cb, seed + 1)),
                           w = cast<float>(random_values(std::size_t{out} * in, seed + 2)),
                           bs = cast<float>(random_values(out, seed + 3)),
                           dy = cast<float>(random_values(std::size_t{n} * out, seed + 4));
  const float* bias_h = bias ? bs.data() : nullptr;

  std::vector<float> y(std::size_t{n} * out), da(std::size_t{n} * ca), db(std::size_t{n} * cb), dw(w.size(), 0.f),
      dbias(out, 0.f);
  if (two) {
    linear2_forward<float>(cpu, cv(a, n, ca), cv(b, n, cb), cv(w, out, in), bias_h, mv(y, n, out));
    linear2_backward<float>(cpu, cv(a, n, ca), cv(b, n, cb), cv(w, out, in), cv(dy, n, out), mv(da, n, ca),
                            mv(db, n, cb), mv(dw, out, in), bias ? dbias.data() : nullptr);
  } else {
    linear_forward<float>(cpu, cv(a, n, ca), cv(w, out, in), bias_h, mv(y, n, out));
    linear_backward<float>(cpu, cv(a, n, ca), cv(w, out, in), cv(dy, n, out), mv(da, n, ca), mv(dw, out, in),
                           bias ? dbias.data() : nullptr);
  }

  // Bounds: the same products over magnitudes, in double.
  const std::vector<double> aa = magnitudes(a), ab = magnitudes(b), aw = magnitudes(w), abs_b = magnitudes(bs),
                            ady = magnitudes(dy);
  std::vector<double> by(y.size()), bda(da.size()), bdb(db.size()), bdw(dw.size(), 0.0), bdbias(out, 0.0);
  linear2_forward<double>(cpu, cv(aa, n, ca), cv(ab, n, cb), cv(aw, out, in), bias ? abs_b.data() : nullptr,
                          mv(by, n, out));
  linear2_backward<double>(cpu, cv(aa, n, ca), cv(ab, n, cb), cv(aw, out, in), cv(ady, n, out), mv(bda, n, ca),
                           mv(bdb, n, cb), mv(bdw, out, in), bdbias.data());

  const Buffer<float> a_d = to_device(a), b_d = to_device(b), w_d = to_device(w), bs_d = to_device(bs),
                      dy_d = to_device(dy);
  Buffer<float> y_d(y.size(), MemorySpace::device), da_d(da.size(), MemorySpace::device),
      db_d(db.size(), MemorySpace::device), dw_d = device_filled(dw.size(), 0.f), dbias_d = device_filled(out, 0.f);
  const float* bias_d = bias ? bs_d.data() : nullptr;
  if (two) {
    linear2_forward<float>(gpu, cv(a_d, n, ca), cv(b_d, n, cb), cv(w_d, out, in), bias_d, mv(y_d, n, out));
    linear2_backward<float>(gpu, cv(a_d, n, ca), cv(b_d, n, cb), cv(w_d, out, in), cv(dy_d, n, out), mv(da_d, n, ca),
                            mv(db_d, n, cb), mv(dw_d, out, in), bias ? dbias_d.data() : nullptr);
  } else {
    linear_forward<float>(gpu, cv(a_d, n, ca), cv(w_d, out, in), bias_d, mv(y_d, n, out));
    linear_backward<float>(gpu, cv(a_d, n, ca), cv(w_d, out, in), cv(dy_d, n, out), mv(da_d, n, ca), mv(dw_d, out, in),
                           bias ? dbias_d.data() : nullptr);
  }
  gpu.synchronize();
  expect_bounded(y_d.to_host(), y, by, "y");
  expect_bounded(da_d.to_host(), da, bda, two ? "da" : "dx");
  if (two) expect_bounded(db_d.to_host(), db, bdb, "db");
  expect_bounded(dw_d.to_host(), dw, bdw, "dw");
  if (bias) expect_bounded(dbias_d.to_host(), dbias, bdbias, "dbias");
}

TEST(NnOpsCuda, LinearMatchesCpuOnOddShapes) {
  FGN_REQUIRE_CUDA();
  Context gpu(Backend::cuda);
  const u32 widths[][2] = {{1, 1},  {3, 5},   {5, 3},   {4, 32},   {32, 4},  {16, 17}, {17, 16},
                           {33, 65}, {65, 33}, {129, 129}, {256, 3}, {3, 256}, {0, 5}};
  unsigned seed = 1000;
  for (const u32 n : {1u, 3u, 5u, 33u, 65u, 129u})
    for (const auto& wd : widths) {
      seed += 7;
      compare_linear(gpu, n, wd[0], 0, wd[1], (seed & 8u) == 0u, seed);
    }
}

// Many rows: many row tiles and many chunks of the weight-gradient reduction.
TEST(NnOpsCuda, LinearMatchesCpuOnManyRows) {
  FGN_REQUIRE_CUDA();
  Context gpu(Backend::cuda);
  const u32 widths[][2] = {{3, 128}, {128, 128}, {65, 129}, {128, 3}};
  unsigned seed = 2000;
  for (const auto& wd : widths) compare_linear(gpu, 100000, wd[0], 0, wd[1], true, seed += 10);
  compare_linear(gpu, 300001, 7, 0, 9, true, seed + 10);
}

TEST(NnOpsCuda, Linear2MatchesCpu) {
  FGN_REQUIRE_CUDA();
  Context gpu(Backend::cuda);
  const u32 shapes[][3] = {{3, 5, 7}, {33, 1, 65}, {64, 64, 128}, {1, 2, 3}, {70, 60, 20}};
  unsigned seed = 3000;
  for (const u32 n : {1u, 65u, 1031u})
    for (const auto& s : shapes) {
      seed += 3;
      compare_linear(gpu, n, s[0], s[1], s[2], (seed & 4u) == 0u, seed);
    }
  compare_linear(gpu, 100000, 64, 64, 128, true, seed + 3);
}

TEST(NnOpsCuda, ReluFoldedIntoTheLayerIsTheLayerThenRelu) {
  FGN_REQUIRE_CUDA();
  Context gpu(Backend::cuda);
  expect_epilogue_folded(gpu, true, false);
}

TEST(NnOpsCuda, ResidualFoldedIntoTheLayerIsTheLayerThenAdd) {
  FGN_REQUIRE_CUDA();
  Context gpu(Backend::cuda);
  expect_epilogue_folded(gpu, false, true);
  expect_epilogue_folded(gpu, true, true);
}

// Skipped outputs: only db of a two-input layer (its output tiles come second), only the bias gradient,
// only dW.
TEST(NnOpsCuda, LinearSkipsNullOutputs) {
  FGN_REQUIRE_CUDA();
  Context gpu(Backend::cuda), cpu(Backend::cpu);
  const u32 n = 77, ca = 40, cb = 9, out = 21, in = ca + cb;
  const std::vector<float> a = cast<float>(random_values(n * ca, 1)), b = cast<float>(random_values(n * cb, 2)),
                           w = cast<float>(random_values(out * in, 3)), dy = cast<float>(random_values(n * out, 4));
  std::vector<float> db(n * cb), dw(out * in, 0.f), dbias(out, 0.f);
  linear2_backward<float>(cpu, cv(a, n, ca), cv(b, n, cb), cv(w, out, in), cv(dy, n, out), MatrixView<float>{},
                          mv(db, n, cb), mv(dw, out, in), dbias.data());
  const Buffer<float> a_d = to_device(a), b_d = to_device(b), w_d = to_device(w), dy_d = to_device(dy);
  Buffer<float> db_d(db.size(), MemorySpace::device), dw_d = device_filled(dw.size(), 0.f),
      dbias_d = device_filled(out, 0.f);
  linear2_backward<float>(gpu, cv(a_d, n, ca), cv(b_d, n, cb), cv(w_d, out, in), cv(dy_d, n, out), MatrixView<float>{},
                          mv(db_d, n, cb), MatrixView<float>{}, dbias_d.data());
  gpu.synchronize();
  const std::vector<float> db_g = db_d.to_host(), dbias_g = dbias_d.to_host();
  for (std::size_t i = 0; i < db.size(); ++i) EXPECT_NEAR(db_g[i], db[i], 1e-5 * out) << i;
  for (u32 o = 0; o < out; ++o) EXPECT_NEAR(dbias_g[o], dbias[o], 1e-5 * n) << o;
  linear2_backward<float>(gpu, cv(a_d, n, ca), cv(b_d, n, cb), cv(w_d, out, in), cv(dy_d, n, out), MatrixView<float>{},
                          MatrixView<float>{}, mv(dw_d, out, in), nullptr);
  gpu.synchronize();
  const std::vector<float> dw_g = dw_d.to_host(), dbias_g2 = dbias_d.to_host();
  for (std::size_t i = 0; i < dw.size(); ++i) EXPECT_NEAR(dw_g[i], dw[i], 1e-5 * n) << i;
  expect_bitwise(dbias_g2, dbias_g, "dbias untouched when skipped");
}

TEST(NnOpsCuda, ElementwiseOpsMatchCpuExactly) {
  FGN_REQUIRE_CUDA();
  Context gpu(Backend::cuda), cpu(Backend::cpu);
  const u32 n = 1237, c = 37;
  const std::vector<float> x = cast<float>(random_values(n * c, 5)), b = cast<float>(random_values(n * c, 6)),
                           dy = cast<float>(random_values(n * c, 7));
  std::vector<float> y(n * c), dx(n * c), s(n * c), acc = x;
  relu_forward<float>(cpu, cv(x, n, c), mv(y, n, c));
  relu_backward<float>(cpu, cv(y, n, c), cv(dy, n, c), mv(dx, n, c));
  add<float>(cpu, cv(x, n, c), cv(b, n, c), mv(s, n, c));
  add_inplace<float>(cpu, mv(acc, n, c), cv(b, n, c));

  const Buffer<float> x_d = to_device(x), b_d = to_device(b), dy_d = to_device(dy);
  Buffer<float> y_d(y.size(), MemorySpace::device), dx_d(dx.size(), MemorySpace::device),
      s_d(s.size(), MemorySpace::device), acc_d = to_device(x);
  relu_forward<float>(gpu, cv(x_d, n, c), mv(y_d, n, c));
  relu_backward<float>(gpu, cv(y_d, n, c), cv(dy_d, n, c), mv(dx_d, n, c));
  add<float>(gpu, cv(x_d, n, c), cv(b_d, n, c), mv(s_d, n, c));
  add_inplace<float>(gpu, mv(acc_d, n, c), cv(b_d, n, c));
  gpu.synchronize();
  expect_bitwise(y_d.to_host(), y, "relu");
  expect_bitwise(dx_d.to_host(), dx, "relu backward");
  expect_bitwise(s_d.to_host(), s, "add");
  expect_bitwise(acc_d.to_host(), acc, "add_inplace");
}

void compare_graph_ops(Context& gpu, const TestGraph& g, u32 c, unsigned seed) {
  SCOPED_TRACE(::testing::Message() << g.num_dst << " destinations, " << g.num_src << " sources, " << g.num_edges()
                                    << " edges, " << c << " columns");
  Context cpu(Backend::cpu);
  const u32 ne = g.num_edges();
  const std::vector<double> wd = edge_weights(g, seed, 4);
  const std::vector<float> w = cast<float>(wd), x = cast<float>(random_values(std::size_t{g.num_src} * c, seed + 1)),
                           xe = cast<float>(random_values(std::size_t{ne} * c, seed + 2)),
                           dm = cast<float>(random_values(std::size_t{g.num_dst} * c, seed + 3)),
                           dye = cast<float>(random_values(std::size_t{ne} * c, seed + 4));
  const std::vector<float> dx0 = cast<float>(random_values(std::size_t{g.num_src} * c, seed + 5));

  std::vector<float> m(std::size_t{g.num_dst} * c), wsum(g.num_dst), dxm = dx0, ye(std::size_t{ne} * c), dxg = dx0,
      s(std::size_t{g.num_dst} * c), dxe(std::size_t{ne} * c);
  const GraphView hv = g.view();
  weighted_mean_forward<float>(cpu, hv, w.data(), cv(x, g.num_src, c), mv(m, g.num_dst, c), wsum.data());
  weighted_mean_backward<float>(cpu, hv, w.data(), wsum.data(), cv(dm, g.num_dst, c), mv(dxm, g.num_src, c));
  gather_src_forward<float>(cpu, hv, cv(x, g.num_src, c), mv(ye, ne, c));
  gather_src_backward<float>(cpu, hv, cv(dye, ne, c), mv(dxg, g.num_src, c));
  segment_sum_forward<float>(cpu, hv, cv(xe, ne, c), mv(s, g.num_dst, c));
  segment_sum_backward<float>(cpu, hv, cv(dm, g.num_dst, c), mv(dxe, ne, c));

  // Bounds over magnitudes (the weights are positive); the += outputs include what was there.
  const std::vector<double> wa = magnitudes(w), xa = magnitudes(x), xea = magnitudes(xe), dma = magnitudes(dm),
                            dyea = magnitudes(dye), wsa = magnitudes(wsum);
  std::vector<double> bm(m.size()), bws(g.num_dst), bdxm = magnitudes(dx0), bdxg = magnitudes(dx0), bs(s.size());
  weighted_mean_forward<double>(cpu, hv, wa.data(), cv(xa, g.num_src, c), mv(bm, g.num_dst, c), bws.data());
  weighted_mean_backward<double>(cpu, hv, wa.data(), wsa.data(), cv(dma, g.num_dst, c), mv(bdxm, g.num_src, c));
  gather_src_backward<double>(cpu, hv, cv(dyea, ne, c), mv(bdxg, g.num_src, c));
  segment_sum_forward<double>(cpu, hv, cv(xea, ne, c), mv(bs, g.num_dst, c));

  const DeviceGraph dg(g);
  const Buffer<float> w_d = to_device(w), x_d = to_device(x), xe_d = to_device(xe), dm_d = to_device(dm),
                      dye_d = to_device(dye);
  Buffer<float> m_d(m.size(), MemorySpace::device), wsum_d(wsum.size(), MemorySpace::device), dxm_d = to_device(dx0),
      ye_d(ye.size(), MemorySpace::device), dxg_d = to_device(dx0), s_d(s.size(), MemorySpace::device),
      dxe_d(dxe.size(), MemorySpace::device);
  weighted_mean_forward<float>(gpu, dg.g, w_d.data(), cv(x_d, g.num_src, c), mv(m_d, g.num_dst, c), wsum_d.data());
  weighted_mean_backward<float>(gpu, dg.g, w_d.data(), wsum_d.data(), cv(dm_d, g.num_dst, c), mv(dxm_d, g.num_src, c));
  gather_src_forward<float>(gpu, dg.g, cv(x_d, g.num_src, c), mv(ye_d, ne, c));
  gather_src_backward<float>(gpu, dg.g, cv(dye_d, ne, c), mv(dxg_d, g.num_src, c));
  segment_sum_forward<float>(gpu, dg.g, cv(xe_d, ne, c), mv(s_d, g.num_dst, c));
  segment_sum_backward<float>(gpu, dg.g, cv(dm_d, g.num_dst, c), mv(dxe_d, ne, c));
  // Weighted segment sums and the message functions' edge constants.
  std::vector<float> sw(s.size()), dxw(dxe.size()), gcn(ne), nrm(ne);
  segment_sum_forward<float>(cpu, hv, cv(xe, ne, c), mv(sw, g.num_dst, c), w.data());
  segment_sum_backward<float>(cpu, hv, cv(dm, g.num_dst, c), mv(dxw, ne, c), w.data());
  gcn_edge_weights<float>(cpu, hv, gcn.data());
  normalise_edge_weights<float>(cpu, hv, w.data(), nrm.data());
  std::vector<double> bsw(s.size());
  segment_sum_forward<double>(cpu, hv, cv(xea, ne, c), mv(bsw, g.num_dst, c), wa.data());
  Buffer<float> sw_d(sw.size(), MemorySpace::device), dxw_d(dxw.size(), MemorySpace::device),
      gcn_d(ne, MemorySpace::device), nrm_d(ne, MemorySpace::device);
  segment_sum_forward<float>(gpu, dg.g, cv(xe_d, ne, c), mv(sw_d, g.num_dst, c), w_d.data());
  segment_sum_backward<float>(gpu, dg.g, cv(dm_d, g.num_dst, c), mv(dxw_d, ne, c), w_d.data());
  gcn_edge_weights<float>(gpu, dg.g, gcn_d.data());
  normalise_edge_weights<float>(gpu, dg.g, w_d.data(), nrm_d.data());
  gpu.synchronize();
  expect_bounded(sw_d.to_host(), sw, bsw, "weighted segment sum");
  expect_bitwise(dxw_d.to_host(), dxw, "weighted segment sum dx");
  expect_bounded(gcn_d.to_host(), gcn, magnitudes(gcn), "gcn edge weights");
  expect_bounded(nrm_d.to_host(), nrm, magnitudes(nrm), "normalised edge weights");
  expect_bounded(m_d.to_host(), m, bm, "weighted mean");
  expect_bounded(wsum_d.to_host(), wsum, bws, "wsum");
  expect_bounded(dxm_d.to_host(), dxm, bdxm, "weighted mean dx");
  expect_bitwise(ye_d.to_host(), ye, "gather");
  expect_bounded(dxg_d.to_host(), dxg, bdxg, "gather dx");
  expect_bounded(s_d.to_host(), s, bs, "segment sum");
  expect_bitwise(dxe_d.to_host(), dxe, "segment sum dx");
}

TEST(NnOpsCuda, GraphOpsMatchCpu) {
  FGN_REQUIRE_CUDA();
  Context gpu(Backend::cuda);
  const TestGraph small = small_graph(), mid = random_graph(1001, 1303, 900, 40, 7),
                  big = random_graph(30011, 20011, 19000, 24, 8);
  unsigned seed = 4000;
  for (const u32 c : {1u, 3u, 16u, 17u, 33u, 64u, 65u, 128u, 129u, 256u}) {
    compare_graph_ops(gpu, small, c, seed += 10);
    compare_graph_ops(gpu, mid, c, seed += 10);
  }
  compare_graph_ops(gpu, big, 65, seed + 10);
  compare_graph_ops(gpu, graph_from_lists(5, {{}, {}, {}}), 8, seed + 20);
}

TEST(NnOpsCuda, MseMatchesCpu) {
  FGN_REQUIRE_CUDA();
  Context gpu(Backend::cuda), cpu(Backend::cpu);
  for (const u32 n : {1u, 7u, 1000u, 654321u})
    for (const u32 c : {1u, 3u, 40u}) {
      if (std::size_t{n} * c > 4000000) continue;
      SCOPED_TRACE(::testing::Message() << n << " x " << c);
      const std::vector<float> y = cast<float>(random_values(std::size_t{n} * c, n + c)),
                               t = cast<float>(random_values(std::size_t{n} * c, n + c + 1));
      std::vector<std::uint8_t> mask(n), none(n, 0);
      for (u32 r = 0; r < n; ++r) mask[r] = (r * 2654435761u >> 7) % 3 != 0 ? 1 : 0;
      const Buffer<float> y_d = to_device(y), t_d = to_device(t);
      const Buffer<std::uint8_t> mask_d = to_device(mask), none_d = to_device(none);
      for (int variant = 0; variant < 3; ++variant) {
        const std::uint8_t* mh = variant == 0 ? nullptr : variant == 1 ? mask.data() : none.data();
        const std::uint8_t* md = variant == 0 ? nullptr : variant == 1 ? mask_d.data() : none_d.data();
        std::vector<float> dy(y.size());
        double loss = -1.0;
        mse_loss<float>(cpu, cv(y, n, c), cv(t, n, c), mh, mv(dy, n, c), &loss);
        Buffer<float> dy_d(y.size(), MemorySpace::device);
        Buffer<double> loss_d(1, MemorySpace::device);
        mse_loss<float>(gpu, cv(y_d, n, c), cv(t_d, n, c), md, mv(dy_d, n, c), loss_d.data());
        gpu.synchronize();
        // The squares are summed in double on both backends, in different orders.
        EXPECT_NEAR(loss_d.to_host()[0], loss, 1e-12 * std::max(1.0, loss)) << "variant " << variant;
        expect_bitwise(dy_d.to_host(), dy, "dy");
      }
    }
}

TEST(NnOpsCuda, AdamMatchesCpuExactly) {
  FGN_REQUIRE_CUDA();
  Context gpu(Backend::cuda), cpu(Backend::cpu);
  const std::size_t n = 100003;
  std::vector<float> p = cast<float>(random_values(n, 1)), m(n, 0.f), v(n, 0.f);
  Buffer<float> p_d = to_device(p), m_d = to_device(m), v_d = to_device(v);
  for (int t = 1; t <= 3; ++t) {
    const std::vector<float> g = cast<float>(random_values(n, 10 + t));
    const Buffer<float> g_d = to_device(g);
    adam_step(cpu, p.data(), g.data(), m.data(), v.data(), n, 1e-3f, 0.9f, 0.999f, 1e-8f, t);
    adam_step(gpu, p_d.data(), g_d.data(), m_d.data(), v_d.data(), n, 1e-3f, 0.9f, 0.999f, 1e-8f, t);
    gpu.synchronize();
  }
  expect_bitwise(p_d.to_host(), p, "p");
  expect_bitwise(m_d.to_host(), m, "m");
  expect_bitwise(v_d.to_host(), v, "v");
}

// Twice the same backward on fresh gradients: bit-identical results.
TEST(NnOpsCuda, BackwardIsDeterministic) {
  FGN_REQUIRE_CUDA();
  Context gpu(Backend::cuda);
  const u32 n = 200003, ca = 65, cb = 30, out = 129, in = ca + cb;
  const Buffer<float> a = to_device(cast<float>(random_values(std::size_t{n} * ca, 1))),
                      b = to_device(cast<float>(random_values(std::size_t{n} * cb, 2))),
                      w = to_device(cast<float>(random_values(std::size_t{out} * in, 3))),
                      dy = to_device(cast<float>(random_values(std::size_t{n} * out, 4)));
  const auto run_linear = [&] {
    Buffer<float> da(std::size_t{n} * ca, MemorySpace::device), db(std::size_t{n} * cb, MemorySpace::device),
        dw = device_filled(std::size_t{out} * in, 0.f), dbias = device_filled(out, 0.f);
    linear2_backward<float>(gpu, cv(a, n, ca), cv(b, n, cb), cv(w, out, in), cv(dy, n, out), mv(da, n, ca),
                            mv(db, n, cb), mv(dw, out, in), dbias.data());
    gpu.synchronize();
    return std::vector<std::vector<float>>{da.to_host(), db.to_host(), dw.to_host(), dbias.to_host()};
  };
  const auto first = run_linear(), second = run_linear();
  for (std::size_t i = 0; i < first.size(); ++i) expect_bitwise(first[i], second[i], "linear gradient " + std::to_string(i));

  const TestGraph g = random_graph(50021, 40009, 40000, 30, 9);
  const DeviceGraph dg(g);
  const u32 c = 64;
  const Buffer<float> w_e = to_device(cast<float>(edge_weights(g, 10))),
                      x = to_device(cast<float>(random_values(std::size_t{g.num_src} * c, 11))),
                      dm = to_device(cast<float>(random_values(std::size_t{g.num_dst} * c, 12))),
                      dye = to_device(cast<float>(random_values(std::size_t{g.num_edges()} * c, 13)));
  const auto run_graph = [&] {
    Buffer<float> m(std::size_t{g.num_dst} * c, MemorySpace::device), wsum(g.num_dst, MemorySpace::device),
        dxm = device_filled(std::size_t{g.num_src} * c, 0.f), dxg = device_filled(std::size_t{g.num_src} * c, 0.f);
    Buffer<double> loss(1, MemorySpace::device);
    Buffer<float> dl(std::size_t{g.num_dst} * c, MemorySpace::device);
    weighted_mean_forward<float>(gpu, dg.g, w_e.data(), cv(x, g.num_src, c), mv(m, g.num_dst, c), wsum.data());
    weighted_mean_backward<float>(gpu, dg.g, w_e.data(), wsum.data(), cv(dm, g.num_dst, c), mv(dxm, g.num_src, c));
    gather_src_backward<float>(gpu, dg.g, cv(dye, g.num_edges(), c), mv(dxg, g.num_src, c));
    mse_loss<float>(gpu, cv(m, g.num_dst, c), cv(dm, g.num_dst, c), nullptr, mv(dl, g.num_dst, c), loss.data());
    gpu.synchronize();
    const std::vector<double> l = loss.to_host();
    return std::make_pair(std::vector<std::vector<float>>{m.to_host(), dxm.to_host(), dxg.to_host(), dl.to_host()}, l);
  };
  const auto g1 = run_graph(), g2 = run_graph();
  for (std::size_t i = 0; i < g1.first.size(); ++i) expect_bitwise(g1.first[i], g2.first[i], "graph op " + std::to_string(i));
  expect_bitwise(g1.second, g2.second, "loss");
}

TEST(NnOpsCuda, BackwardAccumulatesAndOverwritesAsDocumented) {
  FGN_REQUIRE_CUDA();
  Context gpu(Backend::cuda);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const u32 n = 5003, in = 37, out = 19;
  const Buffer<float> x = to_device(cast<float>(random_values(std::size_t{n} * in, 1))),
                      w = to_device(cast<float>(random_values(std::size_t{out} * in, 2))),
                      dy = to_device(cast<float>(random_values(std::size_t{n} * out, 3)));
  const std::vector<float> dw0 = cast<float>(random_values(std::size_t{out} * in, 4)), db0 = cast<float>(random_values(out, 5));
  Buffer<float> dx_f(std::size_t{n} * in, MemorySpace::device), dw_f = device_filled(std::size_t{out} * in, 0.f),
      db_f = device_filled(out, 0.f);
  linear_backward<float>(gpu, cv(x, n, in), cv(w, out, in), cv(dy, n, out), mv(dx_f, n, in), mv(dw_f, out, in), db_f.data());
  Buffer<float> dx = device_filled(std::size_t{n} * in, nan), dw = to_device(dw0), db = to_device(db0);
  linear_backward<float>(gpu, cv(x, n, in), cv(w, out, in), cv(dy, n, out), mv(dx, n, in), mv(dw, out, in), db.data());
  gpu.synchronize();
  expect_bitwise(dx.to_host(), dx_f.to_host(), "dx (=)");
  const std::vector<float> dwh = dw.to_host(), dwf = dw_f.to_host(), dbh = db.to_host(), dbf = db_f.to_host();
  for (std::size_t i = 0; i < dwh.size(); ++i) EXPECT_EQ(dwh[i], dw0[i] + dwf[i]) << "dw (+=) " << i;
  for (u32 o = 0; o < out; ++o) EXPECT_EQ(dbh[o], db0[o] + dbf[o]) << "db (+=) " << o;

  const TestGraph g = random_graph(777, 901, 800, 12, 6);
  const DeviceGraph dg(g);
  const u32 c = 5, ne = g.num_edges();
  const Buffer<float> w_e = to_device(cast<float>(edge_weights(g, 7))),
                      x_s = to_device(cast<float>(random_values(std::size_t{g.num_src} * c, 8))),
                      dm = to_device(cast<float>(random_values(std::size_t{g.num_dst} * c, 9))),
                      dye = to_device(cast<float>(random_values(std::size_t{ne} * c, 10)));
  const std::vector<float> dx0 = cast<float>(random_values(std::size_t{g.num_src} * c, 11));
  Buffer<float> m = device_filled(std::size_t{g.num_dst} * c, nan), wsum = device_filled(g.num_dst, nan);
  weighted_mean_forward<float>(gpu, dg.g, w_e.data(), cv(x_s, g.num_src, c), mv(m, g.num_dst, c), wsum.data());
  Buffer<float> fm = device_filled(std::size_t{g.num_src} * c, 0.f), am = to_device(dx0),
      fg = device_filled(std::size_t{g.num_src} * c, 0.f), ag = to_device(dx0),
      se = device_filled(std::size_t{ne} * c, nan), ge = device_filled(std::size_t{ne} * c, nan);
  weighted_mean_backward<float>(gpu, dg.g, w_e.data(), wsum.data(), cv(dm, g.num_dst, c), mv(fm, g.num_src, c));
  weighted_mean_backward<float>(gpu, dg.g, w_e.data(), wsum.data(), cv(dm, g.num_dst, c), mv(am, g.num_src, c));
  gather_src_backward<float>(gpu, dg.g, cv(dye, ne, c), mv(fg, g.num_src, c));
  gather_src_backward<float>(gpu, dg.g, cv(dye, ne, c), mv(ag, g.num_src, c));
  segment_sum_backward<float>(gpu, dg.g, cv(dm, g.num_dst, c), mv(se, ne, c));
  gather_src_forward<float>(gpu, dg.g, cv(x_s, g.num_src, c), mv(ge, ne, c));
  gpu.synchronize();
  const std::vector<float> fmh = fm.to_host(), amh = am.to_host(), fgh = fg.to_host(), agh = ag.to_host();
  for (std::size_t i = 0; i < dx0.size(); ++i) {
    EXPECT_EQ(amh[i], dx0[i] + fmh[i]) << "weighted mean dx (+=) " << i;
    EXPECT_EQ(agh[i], dx0[i] + fgh[i]) << "gather dx (+=) " << i;
  }
  for (float v : m.to_host()) EXPECT_FALSE(std::isnan(v)) << "m (=)";
  for (float v : wsum.to_host()) EXPECT_FALSE(std::isnan(v)) << "wsum (=)";
  for (float v : se.to_host()) EXPECT_FALSE(std::isnan(v)) << "segment sum dx (=)";
  for (float v : ge.to_host()) EXPECT_FALSE(std::isnan(v)) << "gather y (=)";
}

TEST(NnOpsCuda, ZeroSizesWriteTheDocumentedOutputs) {
  FGN_REQUIRE_CUDA();
  Context gpu(Backend::cuda);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const Buffer<float> w = to_device(cast<float>(random_values(6, 1))), empty(MemorySpace::device);
  Buffer<float> dw = device_filled(6, 1.5f), db = device_filled(2, 2.5f), none(MemorySpace::device);
  linear_forward<float>(gpu, cv(empty, 0, 3), cv(w, 2, 3), db.data(), mv(none, 0, 2));
  linear_backward<float>(gpu, cv(empty, 0, 3), cv(w, 2, 3), cv(empty, 0, 2), mv(none, 0, 3), mv(dw, 2, 3), db.data());
  // No input columns: y = bias, db += Σ dy.
  const Buffer<float> bias = to_device(std::vector<float>{0.5f, -0.25f}),
                      dy = to_device(std::vector<float>{1.f, 2.f, 3.f, 4.f});
  Buffer<float> y = device_filled(4, nan), db2 = device_filled(2, 0.f);
  linear_forward<float>(gpu, cv(empty, 2, 0), cv(empty, 2, 0), bias.data(), mv(y, 2, 2));
  linear_backward<float>(gpu, cv(empty, 2, 0), cv(empty, 2, 0), cv(dy, 2, 2), MatrixView<float>{nullptr, 2, 0},
                         MatrixView<float>{nullptr, 2, 0}, db2.data());

  const TestGraph g = graph_from_lists(4, {{}, {}, {}});
  const DeviceGraph dg(g);
  const Buffer<float> x = to_device(cast<float>(random_values(8, 2)));
  Buffer<float> m = device_filled(6, nan), wsum = device_filled(3, nan), s = device_filled(6, nan), dx = device_filled(8, 1.f);
  weighted_mean_forward<float>(gpu, dg.g, nullptr, cv(x, 4, 2), mv(m, 3, 2), wsum.data());
  segment_sum_forward<float>(gpu, dg.g, cv(empty, 0, 2), mv(s, 3, 2));
  weighted_mean_backward<float>(gpu, dg.g, nullptr, wsum.data(), cv(m, 3, 2), mv(dx, 4, 2));
  gather_src_backward<float>(gpu, dg.g, cv(empty, 0, 2), mv(dx, 4, 2));
  Buffer<double> loss = to_device(std::vector<double>{-1.0});
  mse_loss<float>(gpu, cv(empty, 0, 3), cv(empty, 0, 3), nullptr, mv(none, 0, 3), loss.data());
  gpu.synchronize();
  EXPECT_EQ(dw.to_host(), std::vector<float>(6, 1.5f));
  EXPECT_EQ(db.to_host(), std::vector<float>(2, 2.5f));
  EXPECT_EQ(y.to_host(), (std::vector<float>{0.5f, -0.25f, 0.5f, -0.25f}));
  EXPECT_EQ(db2.to_host(), (std::vector<float>{4.f, 6.f}));
  EXPECT_EQ(m.to_host(), std::vector<float>(6, 0.f));
  EXPECT_EQ(wsum.to_host(), std::vector<float>(3, 0.f));
  EXPECT_EQ(s.to_host(), std::vector<float>(6, 0.f));
  EXPECT_EQ(dx.to_host(), std::vector<float>(8, 1.f));
  EXPECT_EQ(loss.to_host()[0], 0.0);
}

}  // namespace
}  // namespace fgn::nn
