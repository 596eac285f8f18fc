// The node- and edge-focused networks: whole-network gradients against central finite differences
// (double precision, CPU), permutation equivariance, inference against forward, a small learning
// problem whose loss must fall, and CUDA against CPU.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <numeric>
#include <random>

#include "cpu_isa.hpp"
#include "fgn/nn/networks.hpp"
#include "fgn/nn/ops.hpp"
#include "test_util.hpp"

namespace fgn::nn {
namespace {

// A random graph: every node gets 0..max_in in-edges from random sources (repeats allowed), some
// nodes none. Host arrays plus the views the networks take.
struct TestGraph {
  std::uint32_t n = 0;
  std::vector<std::uint32_t> offsets, src, dst, t_offsets, t_edges;
  std::vector<double> weight;
  GraphView view() const {
    return {n, n, static_cast<std::uint32_t>(src.size()), offsets.data(), src.data(), dst.data(), t_offsets.data(),
            t_edges.data()};
  }
};

TestGraph random_graph(std::uint32_t n, int max_in, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> deg(0, max_in);
  std::uniform_int_distribution<std::uint32_t> node(0, n - 1);
  std::uniform_real_distribution<double> w(0.05, 1.0);
  TestGraph g;
  g.n = n;
  g.offsets.push_back(0);
  for (std::uint32_t i = 0; i < n; ++i) {
    const int d = i % 5 == 4 ? 0 : deg(rng);
    for (int k = 0; k < d; ++k) {
      g.src.push_back(node(rng));
      g.dst.push_back(i);
      g.weight.push_back(w(rng));
    }
    g.offsets.push_back(static_cast<std::uint32_t>(g.src.size()));
  }
  g.t_offsets.resize(n + 1);
  g.t_edges.resize(g.src.size());
  build_transpose(n, static_cast<std::uint32_t>(g.src.size()), g.src.data(), g.t_offsets.data(), g.t_edges.data());
  return g;
}

NetworkConfig small_config(NetworkConfig::Kind kind, int layers, bool residual) {
  NetworkConfig c;
  c.kind = kind;
  c.inputs = kind == NetworkConfig::Kind::node ? 4 : 6;
  c.outputs = 3;
  c.latent = 6;
  c.encoder_hidden = {5};
  c.update_hidden = {4};
  c.message_hidden = {5};
  c.decoder_hidden = {4};
  c.layers = layers;
  c.residual = residual;
  return c;
}

// L = Σ r ⊙ output, and its gradient with respect to the parameters.
double loss_and_grad(const Network<double>& net, const std::vector<double>& params, const GraphBatch<double>& b,
                     const std::vector<double>& r, std::vector<double>* grad) {
  Context ctx(Backend::cpu);
  NetworkCache<double> cache(MemorySpace::host);
  Matrix<double> out(MemorySpace::host);
  net.forward(ctx, params.data(), b, out, &cache);
  double l = 0;
  for (std::size_t i = 0; i < out.size(); ++i) l += r[i] * out.data()[i];
  if (grad) {
    grad->assign(params.size(), 0.0);
    MatrixView<const double> dout{r.data(), out.rows(), out.cols()};
    net.backward(ctx, params.data(), b, cache, dout, grad->data());
  }
  return l;
}

void check_gradients(const NetworkConfig& config, unsigned seed) {
  const TestGraph g = random_graph(23, 4, seed);
  const bool node = config.kind == NetworkConfig::Kind::node;
  const std::size_t rows = node ? g.n : g.src.size();
  std::mt19937 rng(seed + 1);
  std::normal_distribution<double> nd(0.0, 1.0);
  std::vector<double> feat(rows * static_cast<std::size_t>(config.inputs));
  for (double& x : feat) x = nd(rng);
  GraphBatch<double> b;
  b.graph = g.view();
  b.edge_weight = g.weight.data();
  b.features = {feat.data(), static_cast<std::uint32_t>(rows), static_cast<std::uint32_t>(config.inputs)};
  b.output_rows = node ? 17 : g.n;  // node network: decode a prefix only
  Network<double> net(config, MemorySpace::host);
  const auto pf = initial_parameters(config, seed);
  std::vector<double> params(pf.begin(), pf.end());
  std::vector<double> r(static_cast<std::size_t>(b.output_rows) * config.outputs);
  for (double& x : r) x = nd(rng);
  std::vector<double> grad;
  loss_and_grad(net, params, b, r, &grad);
  // Every parameter (the networks are small): central differences.
  const double h = 1e-6;
  double worst = 0;
  for (std::size_t k = 0; k < params.size(); ++k) {
    std::vector<double> p = params;
    p[k] += h;
    const double lp = loss_and_grad(net, p, b, r, nullptr);
    p[k] -= 2 * h;
    const double lm = loss_and_grad(net, p, b, r, nullptr);
    const double fd = (lp - lm) / (2 * h);
    const double err = std::abs(fd - grad[k]) / std::max(1.0, std::abs(fd));
    worst = std::max(worst, err);
    ASSERT_LT(err, 1e-6) << "parameter " << k << ": finite difference " << fd << ", backward " << grad[k];
  }
  EXPECT_LT(worst, 1e-6);
  // The gradient is not trivially zero.
  EXPECT_GT(std::accumulate(grad.begin(), grad.end(), 0.0, [](double a, double x) { return a + std::abs(x); }), 1e-3);
}

TEST(NnNetworks, NodeNetworkGradientsMatchFiniteDifferences) {
  check_gradients(small_config(NetworkConfig::Kind::node, 2, true), 3);
  check_gradients(small_config(NetworkConfig::Kind::node, 1, false), 4);
  check_gradients(small_config(NetworkConfig::Kind::node, 0, true), 5);  // encoder–decoder only
}

// A node network's outputs for every node of g (features feat, edge weights w), on the CPU; its
// inference pass must give the same bits.
std::vector<double> node_outputs(const NetworkConfig& config, const std::vector<double>& params, const TestGraph& g,
                                 const std::vector<double>& feat, const std::vector<double>& w) {
  GraphBatch<double> b;
  b.graph = g.view();
  b.edge_weight = w.data();
  b.features = {feat.data(), g.n, static_cast<std::uint32_t>(config.inputs)};
  b.output_rows = g.n;
  Context ctx(Backend::cpu);
  NetworkCache<double> cache(MemorySpace::host), scratch(MemorySpace::host);
  Matrix<double> out(MemorySpace::host), inferred(MemorySpace::host);
  Network<double>(config, MemorySpace::host).forward(ctx, params.data(), b, out, &cache);
  Network<double>(config, MemorySpace::host).infer(ctx, params.data(), b, inferred, scratch);
  EXPECT_EQ(std::memcmp(inferred.data(), out.data(), out.size() * sizeof(double)), 0) << "infer and forward";
  return out.buffer().to_host();
}

// GraphSAGE's mean aggregator (paper Table 3): the gradients, and the edges' weights ignored (the
// output equals the kernel network's on a graph whose weights are all 1).
TEST(NnNetworks, MeanMessageNetworkGradientsAndWeights) {
  NetworkConfig c = small_config(NetworkConfig::Kind::node, 2, true);
  c.message = NetworkConfig::Message::mean;
  check_gradients(c, 9);
  TestGraph g = random_graph(23, 4, 10);
  std::mt19937 rng(11);
  std::normal_distribution<double> nd(0.0, 1.0);
  std::vector<double> feat(static_cast<std::size_t>(g.n) * c.inputs);
  for (double& x : feat) x = nd(rng);
  const auto pf = initial_parameters(c, 12);
  const std::vector<double> params(pf.begin(), pf.end());
  const auto run = [&](const NetworkConfig& config, const std::vector<double>& w) {
    return node_outputs(config, params, g, feat, w);
  };
  NetworkConfig kernel = c;
  kernel.message = NetworkConfig::Message::kernel;
  const std::vector<double> ones(g.weight.size(), 1.0);
  const std::vector<double> mean_out = run(c, g.weight), kernel_ones = run(kernel, ones), kernel_w = run(kernel, g.weight);
  ASSERT_EQ(mean_out.size(), kernel_ones.size());
  EXPECT_EQ(std::memcmp(mean_out.data(), kernel_ones.data(), mean_out.size() * sizeof(double)), 0);
  double differ = 0;
  for (std::size_t i = 0; i < mean_out.size(); ++i) differ = std::max(differ, std::abs(mean_out[i] - kernel_w[i]));
  EXPECT_GT(differ, 1e-6);  // the kernel network does weigh its edges
}

// GCN's and a graph network's message functions (paper Table 3): the whole network's gradients,
// through the edges' constants and (gn) the edge MLP; gn's parameters include one Θ per layer.
TEST(NnNetworks, GcnAndGnMessageNetworkGradients) {
  for (const auto m : {NetworkConfig::Message::gcn, NetworkConfig::Message::gn}) {
    SCOPED_TRACE(to_string(m));
    NetworkConfig c = small_config(NetworkConfig::Kind::node, 2, true);
    c.message = m;
    check_gradients(c, 13);
    c.residual = false;
    c.layers = 1;
    check_gradients(c, 14);
  }
  NetworkConfig c;
  c.inputs = 8;
  c.outputs = 3;
  const std::size_t kernel_count = make_layout(c).parameter_count;
  c.message = NetworkConfig::Message::gcn;
  EXPECT_EQ(make_layout(c).parameter_count, kernel_count);
  c.message = NetworkConfig::Message::gn;
  const NetworkLayout gn = make_layout(c);
  EXPECT_EQ(gn.parameter_count, kernel_count + 2 * (128 * 32 + 32 + 32 * 64 + 64));  // Θ [128, 32, 64] per layer
  ASSERT_EQ(gn.message.size(), 2u);
  EXPECT_TRUE(std::any_of(gn.slices.begin(), gn.slices.end(), [](const auto& sl) { return sl.name == "message.1.0.weight"; }));
  NetworkConfig::Message parsed;
  for (const char* name : {"kernel", "mean", "gcn", "gn"}) {
    ASSERT_TRUE(message_from_string(name, parsed)) << name;
    EXPECT_STREQ(to_string(parsed), name);
  }
  EXPECT_FALSE(message_from_string("sage", parsed));
}

// The message functions are different functions of the same parameters' shapes: on one graph and
// one set of parameters, kernel, mean and gcn give different outputs, and gcn ignores the edges'
// kernel weights while gn reads them.
TEST(NnNetworks, MessageFunctionsDifferAndReadTheirWeights) {
  TestGraph g = random_graph(23, 4, 20);
  std::mt19937 rng(21);
  std::normal_distribution<double> nd(0.0, 1.0);
  NetworkConfig base = small_config(NetworkConfig::Kind::node, 2, true);
  std::vector<double> feat(static_cast<std::size_t>(g.n) * base.inputs);
  for (double& x : feat) x = nd(rng);
  const auto run = [&](NetworkConfig::Message m, const std::vector<double>& w) {
    NetworkConfig c = base;
    c.message = m;
    const auto pf = initial_parameters(c, 22);
    return node_outputs(c, std::vector<double>(pf.begin(), pf.end()), g, feat, w);
  };
  const auto max_diff = [](const std::vector<double>& a, const std::vector<double>& b) {
    double d = 0;
    for (std::size_t i = 0; i < a.size(); ++i) d = std::max(d, std::abs(a[i] - b[i]));
    return d;
  };
  std::vector<double> w2 = g.weight;
  for (double& x : w2) x = x * x + 0.1;
  const auto kernel = run(NetworkConfig::Message::kernel, g.weight), mean = run(NetworkConfig::Message::mean, g.weight),
             gcn = run(NetworkConfig::Message::gcn, g.weight), gcn2 = run(NetworkConfig::Message::gcn, w2),
             gn = run(NetworkConfig::Message::gn, g.weight), gn2 = run(NetworkConfig::Message::gn, w2);
  EXPECT_GT(max_diff(gcn, mean), 1e-6);
  EXPECT_GT(max_diff(gcn, kernel), 1e-6);
  EXPECT_EQ(max_diff(gcn, gcn2), 0.0);
  EXPECT_GT(max_diff(gn, gn2), 1e-6);
}

TEST(NnNetworks, EdgeNetworkGradientsMatchFiniteDifferences) {
  check_gradients(small_config(NetworkConfig::Kind::edge, 1, true), 6);
  check_gradients(small_config(NetworkConfig::Kind::edge, 2, true), 7);  // with a node update
  check_gradients(small_config(NetworkConfig::Kind::edge, 3, false), 8);
}

TEST(NnNetworks, LayoutMatchesThePaperSizes) {
  NetworkConfig c;  // defaults: encoder [in, 32, 64], Φ [128, 32, 64], decoder [64, 32, out], 2 layers
  c.inputs = 8;
  c.outputs = 3;
  const NetworkLayout l = make_layout(c);
  const std::size_t enc = 8 * 32 + 32 + 32 * 64 + 64, upd = 128 * 32 + 32 + 32 * 64 + 64, dec = 64 * 32 + 32 + 32 * 3 + 3;
  EXPECT_EQ(l.parameter_count, enc + 2 * upd + dec);
  EXPECT_EQ(l.slices.front().name, "encoder.0.weight");
  NetworkConfig e = c;
  e.kind = NetworkConfig::Kind::edge;
  e.inputs = 6;
  e.layers = 1;  // one message layer, no node update (it would feed nothing)
  EXPECT_EQ(make_layout(e).parameter_count,
            (6 * 32 + 32 + 32 * 64 + 64) + upd /* message */ + dec);
}

// Relabelling the nodes relabels the outputs.
TEST(NnNetworks, PermutingNodesPermutesOutputs) {
  const NetworkConfig config = small_config(NetworkConfig::Kind::node, 2, true);
  const TestGraph g = random_graph(30, 5, 11);
  std::vector<std::uint32_t> perm(g.n);
  std::iota(perm.begin(), perm.end(), 0u);
  std::mt19937 rng(2);
  std::shuffle(perm.begin(), perm.end(), rng);  // new index of old node i: perm[i]
  std::vector<std::uint32_t> inv(g.n);
  for (std::uint32_t i = 0; i < g.n; ++i) inv[perm[i]] = i;
  TestGraph h;
  h.n = g.n;
  h.offsets.push_back(0);
  for (std::uint32_t ni = 0; ni < g.n; ++ni) {
    const std::uint32_t oi = inv[ni];
    for (std::uint32_t e = g.offsets[oi]; e < g.offsets[oi + 1]; ++e) {
      h.src.push_back(perm[g.src[e]]);
      h.dst.push_back(ni);
      h.weight.push_back(g.weight[e]);
    }
    h.offsets.push_back(static_cast<std::uint32_t>(h.src.size()));
  }
  h.t_offsets.resize(h.n + 1);
  h.t_edges.resize(h.src.size());
  build_transpose(h.n, static_cast<std::uint32_t>(h.src.size()), h.src.data(), h.t_offsets.data(), h.t_edges.data());
  std::normal_distribution<double> nd;
  std::vector<double> feat(g.n * 4), feat_p(g.n * 4);
  for (double& x : feat) x = nd(rng);
  for (std::uint32_t i = 0; i < g.n; ++i)
    for (int c = 0; c < 4; ++c) feat_p[perm[i] * 4 + c] = feat[i * 4 + c];
  const auto pf = initial_parameters(config, 1);
  const std::vector<double> params(pf.begin(), pf.end());
  Network<double> net(config, MemorySpace::host);
  Context ctx(Backend::cpu);
  auto run = [&](const TestGraph& gr, const std::vector<double>& f) {
    GraphBatch<double> b;
    b.graph = gr.view();
    b.edge_weight = gr.weight.data();
    b.features = {f.data(), gr.n, 4};
    b.output_rows = gr.n;
    NetworkCache<double> cache(MemorySpace::host);
    Matrix<double> out(MemorySpace::host);
    net.forward(ctx, params.data(), b, out, &cache);
    return std::vector<double>(out.data(), out.data() + out.size());
  };
  const auto a = run(g, feat), b = run(h, feat_p);
  for (std::uint32_t i = 0; i < g.n; ++i)
    for (int c = 0; c < 3; ++c) EXPECT_NEAR(b[perm[i] * 3 + c], a[i * 3 + c], 1e-12);
}

// A learning problem only message passing solves: predict the kernel-weighted mean of the
// neighbours' first feature (and its square). A few hundred Adam steps must cut the loss tenfold.
void learning_problem(Backend backend, int steps, double factor) {
  NetworkConfig c;
  c.kind = NetworkConfig::Kind::node;
  c.inputs = 2;
  c.outputs = 2;
  c.latent = 16;
  c.encoder_hidden = {16};
  c.update_hidden = {16};
  c.decoder_hidden = {16};
  c.layers = 1;
  const TestGraph g = random_graph(200, 6, 21);
  std::mt19937 rng(3);
  std::normal_distribution<float> nd;
  std::vector<float> feat(g.n * 2), target(g.n * 2);
  for (std::uint32_t i = 0; i < g.n; ++i) {
    feat[i * 2] = nd(rng);
    feat[i * 2 + 1] = 1.f;
  }
  for (std::uint32_t i = 0; i < g.n; ++i) {
    double s = 0, w = 0;
    for (std::uint32_t e = g.offsets[i]; e < g.offsets[i + 1]; ++e) {
      s += g.weight[e] * feat[g.src[e] * 2];
      w += g.weight[e];
    }
    const double m = w > 0 ? s / w : 0.0;
    target[i * 2] = static_cast<float>(m);
    target[i * 2 + 1] = static_cast<float>(m * m);
  }
  Context ctx(backend);
  const MemorySpace sp = ctx.space();
  std::vector<float> wf(g.weight.begin(), g.weight.end());
  auto d_off = Buffer<std::uint32_t>::from_host(g.offsets, sp), d_src = Buffer<std::uint32_t>::from_host(g.src, sp),
       d_dst = Buffer<std::uint32_t>::from_host(g.dst, sp), d_toff = Buffer<std::uint32_t>::from_host(g.t_offsets, sp),
       d_tedge = Buffer<std::uint32_t>::from_host(g.t_edges, sp);
  auto d_w = Buffer<float>::from_host(wf, sp), d_feat = Buffer<float>::from_host(feat, sp),
       d_target = Buffer<float>::from_host(target, sp);
  GraphBatch<float> b;
  b.graph = {g.n, g.n, static_cast<std::uint32_t>(g.src.size()), d_off.data(), d_src.data(), d_dst.data(),
             d_toff.data(), d_tedge.data()};
  b.edge_weight = d_w.data();
  b.features = {d_feat.data(), g.n, 2};
  b.output_rows = g.n;
  Network<float> net(c, sp);
  auto params = Buffer<float>::from_host(initial_parameters(c, 9), sp);
  Buffer<float> grad(params.size(), sp), m(params.size(), sp), v(params.size(), sp);
  m.fill_zero();
  v.fill_zero();
  NetworkCache<float> cache(sp);
  Matrix<float> out(sp), dout(sp);
  Buffer<double> loss(1, sp);
  double first = 0, last = 0;
  for (int t = 1; t <= steps; ++t) {
    net.forward(ctx, params.data(), b, out, &cache);
    dout.resize(out.rows(), out.cols());
    mse_loss<float>(ctx, out.view(), {d_target.data(), g.n, 2}, nullptr, dout.view(), loss.data());
    grad.fill_zero();
    net.backward(ctx, params.data(), b, cache, dout.view(), grad.data());
    adam_step(ctx, params.data(), grad.data(), m.data(), v.data(), params.size(), 3e-3f, 0.9f, 0.999f, 1e-8f, t);
    ctx.synchronize();
    const double l = loss.to_host()[0];
    if (t == 1) first = l;
    last = l;
  }
  EXPECT_LT(last, first / factor) << "loss " << first << " -> " << last;
}

// infer gives forward's output to the last bit (it runs the same kernels in the same order, row block
// by row block), with every instruction set the CPU kernels are built for, in float and in double.
template <class T>
void expect_infer_is_forward(const NetworkConfig& config, std::uint32_t n, std::uint32_t output_rows) {
  const TestGraph g = random_graph(n, 9, 17);
  const bool node = config.kind == NetworkConfig::Kind::node;
  const std::size_t rows = node ? g.n : g.src.size();
  std::mt19937 rng(5);
  std::normal_distribution<double> nd(0.0, 1.0);
  std::vector<T> feat(rows * static_cast<std::size_t>(config.inputs));
  for (T& x : feat) x = static_cast<T>(nd(rng));
  const std::vector<T> weight(g.weight.begin(), g.weight.end());
  const auto pf = initial_parameters(config, 9);
  const std::vector<T> params(pf.begin(), pf.end());
  GraphBatch<T> b;
  b.graph = g.view();
  b.edge_weight = weight.data();
  b.features = {feat.data(), static_cast<std::uint32_t>(rows), static_cast<std::uint32_t>(config.inputs)};
  b.output_rows = node ? output_rows : g.n;
  Network<T> net(config, MemorySpace::host);
  Context ctx(Backend::cpu);
  const fgn::detail::cpu::Isa best = fgn::detail::cpu::best_isa();
  for (int isa = 0; isa <= static_cast<int>(best); ++isa) {
    fgn::detail::cpu::cap_isa(static_cast<fgn::detail::cpu::Isa>(isa));
    NetworkCache<T> cache(MemorySpace::host), scratch(MemorySpace::host);
    Matrix<T> out(MemorySpace::host), inferred(MemorySpace::host);
    net.forward(ctx, params.data(), b, out, &cache);
    for (int run = 0; run < 2; ++run) {  // the second run reuses the scratch
      net.infer(ctx, params.data(), b, inferred, scratch);
      ASSERT_EQ(inferred.rows(), out.rows());
      ASSERT_EQ(inferred.cols(), out.cols());
      EXPECT_EQ(std::memcmp(inferred.data(), out.data(), out.size() * sizeof(T)), 0)
          << to_string(static_cast<fgn::detail::cpu::Isa>(isa)) << ", run " << run;
    }
  }
  fgn::detail::cpu::cap_isa(best);
}

TEST(NnNetworks, InferIsForwardBitForBit) {
  for (const bool residual : {true, false}) {
    for (const int layers : {0, 1, 2}) {
      SCOPED_TRACE(::testing::Message() << layers << " layers, residual " << residual);
      NetworkConfig c = small_config(NetworkConfig::Kind::node, layers, residual);
      expect_infer_is_forward<double>(c, 300, 217);
      c.latent = 64;
      c.encoder_hidden = {32};
      c.update_hidden = {32};
      c.decoder_hidden = {32};
      expect_infer_is_forward<float>(c, 1000, 1000);
      expect_infer_is_forward<double>(c, 200, 131);
    }
  }
  expect_infer_is_forward<float>(small_config(NetworkConfig::Kind::edge, 2, true), 300, 0);
}

TEST(NnNetworks, LearnsAKernelWeightedMeanOnTheCpu) { learning_problem(Backend::cpu, 400, 10.0); }

TEST(NnNetworksCuda, LearnsAKernelWeightedMean) {
  FGN_REQUIRE_CUDA();
  learning_problem(Backend::cuda, 400, 10.0);
}

// Forward and backward of both networks, CUDA against CPU (float).
TEST(NnNetworksCuda, ForwardAndBackwardAgreeWithCpu) {
  FGN_REQUIRE_CUDA();
  for (int variant = 0; variant < 5; ++variant) {
    const auto kind = variant == 1 ? NetworkConfig::Kind::edge : NetworkConfig::Kind::node;
    NetworkConfig c = small_config(kind, 2, true);
    c.latent = 32;
    if (variant == 2) c.message = NetworkConfig::Message::mean;
    if (variant == 3) c.message = NetworkConfig::Message::gcn;
    if (variant == 4) c.message = NetworkConfig::Message::gn;
    SCOPED_TRACE(::testing::Message() << "variant " << variant);
    const TestGraph g = random_graph(3000, 20, 5);
    const bool node = kind == NetworkConfig::Kind::node;
    const std::size_t rows = node ? g.n : g.src.size();
    std::mt19937 rng(4);
    std::normal_distribution<float> nd;
    std::vector<float> feat(rows * static_cast<std::size_t>(c.inputs)), wf(g.weight.begin(), g.weight.end());
    for (float& x : feat) x = nd(rng);
    std::vector<float> r(static_cast<std::size_t>(g.n) * c.outputs);
    for (float& x : r) x = nd(rng);
    const auto params = initial_parameters(c, 2);
    std::vector<float> out_of[2], grad_of[2];
    for (int bi = 0; bi < 2; ++bi) {
      Context ctx(bi == 0 ? Backend::cpu : Backend::cuda);
      const MemorySpace sp = ctx.space();
      auto d_off = Buffer<std::uint32_t>::from_host(g.offsets, sp), d_src = Buffer<std::uint32_t>::from_host(g.src, sp),
           d_dst = Buffer<std::uint32_t>::from_host(g.dst, sp),
           d_toff = Buffer<std::uint32_t>::from_host(g.t_offsets, sp),
           d_tedge = Buffer<std::uint32_t>::from_host(g.t_edges, sp);
      auto d_w = Buffer<float>::from_host(wf, sp), d_feat = Buffer<float>::from_host(feat, sp),
           d_r = Buffer<float>::from_host(r, sp), d_p = Buffer<float>::from_host(params, sp);
      GraphBatch<float> b;
      b.graph = {g.n, g.n, static_cast<std::uint32_t>(g.src.size()), d_off.data(), d_src.data(), d_dst.data(),
                 d_toff.data(), d_tedge.data()};
      b.edge_weight = d_w.data();
      b.features = {d_feat.data(), static_cast<std::uint32_t>(rows), static_cast<std::uint32_t>(c.inputs)};
      b.output_rows = g.n;
      Network<float> net(c, sp);
      NetworkCache<float> cache(sp);
      Matrix<float> out(sp);
      Buffer<float> grad(params.size(), sp);
      grad.fill_zero();
      net.forward(ctx, d_p.data(), b, out, &cache);
      net.backward(ctx, d_p.data(), b, cache, {d_r.data(), out.rows(), out.cols()}, grad.data());
      ctx.synchronize();
      out_of[bi] = out.buffer().to_host();
      grad_of[bi] = grad.to_host();
    }
    // float arithmetic in different orders: relative agreement to ~1e-5 of the vectors' norms.
    auto rel = [](const std::vector<float>& a, const std::vector<float>& b) {
      double num = 0, den = 0;
      for (std::size_t i = 0; i < a.size(); ++i) {
        num += (a[i] - b[i]) * static_cast<double>(a[i] - b[i]);
        den += a[i] * static_cast<double>(a[i]);
      }
      return std::sqrt(num / std::max(den, 1e-30));
    };
    EXPECT_LT(rel(out_of[0], out_of[1]), 1e-5) << (node ? "node" : "edge") << " forward";
    EXPECT_LT(rel(grad_of[0], grad_of[1]), 1e-4) << (node ? "node" : "edge") << " backward";
  }
}

}  // namespace
}  // namespace fgn::nn
