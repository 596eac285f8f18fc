// Forward and backward passes of the node- and edge-focused networks (nn/networks.hpp), composed of
// the operations of nn/ops.hpp, so they run on either backend.
#include "fgn/nn/networks.hpp"

#include <algorithm>
#include <cmath>
#include <optional>
#include <random>

#include "fgn/error.hpp"
#include "fgn/nn/ops.hpp"
#include "nn_cpu_kernels.hpp"

namespace fgn::nn {

namespace {

MlpLayout mlp_layout(int in, const std::vector<int>& hidden, int out, int split, std::size_t& offset,
                     const std::string& name, std::vector<NetworkLayout::Slice>& slices) {
  MlpLayout m;
  m.sizes.push_back(in);
  for (int h : hidden) m.sizes.push_back(h);
  m.sizes.push_back(out);
  m.split = split;
  for (std::size_t k = 0; k + 1 < m.sizes.size(); ++k) {
    const int fan_in = m.sizes[k], fan_out = m.sizes[k + 1];
    m.weight_offset.push_back(offset);
    slices.push_back({name + "." + std::to_string(k) + ".weight", offset, fan_out, fan_in});
    offset += static_cast<std::size_t>(fan_in) * fan_out;
    m.bias_offset.push_back(offset);
    slices.push_back({name + "." + std::to_string(k) + ".bias", offset, fan_out, 0});
    offset += static_cast<std::size_t>(fan_out);
  }
  return m;
}

template <class T>
MatrixView<const T> cview(const Matrix<T>& m) {
  return m.view();
}
template <class T>
MatrixView<const T> prefix(MatrixView<const T> m, std::uint32_t rows) {
  return {m.data, rows, m.cols};
}
template <class T>
MatrixView<T> prefix(MatrixView<T> m, std::uint32_t rows) {
  return {m.data, rows, m.cols};
}

// The matrices a network's forward keeps, and its backward's scratch, in one NetworkCache.
// Indices into cache.mats are handed out in a fixed order by a Slots counter, the same in forward
// and backward, so the cache needs no bookkeeping of its own.
template <class T>
struct Slots {
  NetworkCache<T>& cache;
  MemorySpace space;
  std::size_t next = 0;
  Matrix<T>& get(std::uint32_t rows, std::uint32_t cols) {
    while (cache.mats.size() <= next) cache.mats.emplace_back(space);
    Matrix<T>& m = cache.mats[next++];
    m.resize(rows, cols);
    return m;
  }
};

// One MLP: forward keeps each layer's output (ReLU applied except after the last layer).
template <class T>
struct MlpPass {
  const MlpLayout& layout;
  const T* params;
  std::vector<Matrix<T>*> act;  // act[k]: output of layer k

  MatrixView<const T> weight(std::size_t k) const {
    return {params + layout.weight_offset[k], static_cast<std::uint32_t>(layout.sizes[k + 1]),
            static_cast<std::uint32_t>(layout.sizes[k])};
  }
  const T* bias(std::size_t k) const { return params + layout.bias_offset[k]; }
  std::size_t layers() const { return layout.sizes.size() - 1; }

  // Input x (layout.split == 0) or the concatenation [a | b]. A residual (rows × the output width) is
  // added to the last layer's output as it is stored, so act.back() holds output + residual (the
  // backward never reads the last layer's output).
  MatrixView<const T> forward(Context& ctx, Slots<T>& slots, MatrixView<const T> a, MatrixView<const T> b,
                              MatrixView<const T> residual = {}) {
    const std::uint32_t rows = a.rows;
    act.clear();
    MatrixView<const T> in = a;
    for (std::size_t k = 0; k < layers(); ++k) {
      Matrix<T>& y = slots.get(rows, static_cast<std::uint32_t>(layout.sizes[k + 1]));
      const bool last = k + 1 == layers();
      const MatrixView<const T> r = last ? residual : MatrixView<const T>{};
      if (k == 0 && layout.split > 0) {
        linear2_forward<T>(ctx, a, b, weight(0), bias(0), y.view(), !last, r);
      } else {
        linear_forward<T>(ctx, in, weight(k), bias(k), y.view(), !last, r);
      }
      act.push_back(&y);
      in = cview(y);
    }
    return in;
  }

  // Given d(output), accumulates parameter gradients and writes the input gradient(s) (= ; skipped
  // when null).
  void backward(Context& ctx, Slots<T>& slots, MatrixView<const T> a, MatrixView<const T> b,
                MatrixView<const T> dout, T* grad, MatrixView<T> da, MatrixView<T> db) {
    const std::uint32_t rows = a.rows;
    MatrixView<const T> dz = dout;
    for (std::size_t kk = layers(); kk-- > 0;) {
      MatrixView<T> dw{grad + layout.weight_offset[kk], static_cast<std::uint32_t>(layout.sizes[kk + 1]),
                       static_cast<std::uint32_t>(layout.sizes[kk])};
      T* dbias = grad + layout.bias_offset[kk];
      if (kk == 0) {
        if (layout.split > 0) {
          linear2_backward<T>(ctx, a, b, weight(0), dz, da, db, dw, dbias);
        } else {
          linear_backward<T>(ctx, a, weight(0), dz, da, dw, dbias);
        }
      } else {
        Matrix<T>& dprev = slots.get(rows, static_cast<std::uint32_t>(layout.sizes[kk]));
        linear_backward<T>(ctx, cview(*act[kk - 1]), weight(kk), dz, dprev.view(), dw, dbias);
        relu_backward<T>(ctx, cview(*act[kk - 1]), cview(dprev), dprev.view());
        dz = cview(dprev);
      }
    }
  }

  static void copy_into(Context& ctx, MatrixView<const T> src, MatrixView<T> dst) {
    if (src.size() > 0)
      detail::copy_bytes(dst.data, ctx.space(), src.data, ctx.space(), src.size() * sizeof(T), ctx.stream());
  }
};

template <class T>
void zero(Context& ctx, MatrixView<T> m) {
  if (m.size() > 0) detail::fill_bytes(m.data, ctx.space(), 0, m.size() * sizeof(T), ctx.stream());
}

// ----- inference on the CPU: every MLP row block by row block --------------------------------------
// The same kernels in the same order as the layer-by-layer pass (so the same numbers to the last
// bit), but each block of rows goes through all layers of an MLP (ReLU, residual add and the
// kernel-weighted mean that feeds it included) while its activations are in cache; only the latent
// states of all nodes are written out.

// An MLP's layers packed for the CPU kernels.
template <class T>
struct PackedMlp {
  std::vector<cpu::PackedWeights<T>> w;
  std::vector<const T*> bias;
  std::uint32_t ca = 0, cb = 0;  // the first layer's input: [a | b] with widths ca and cb (cb = 0: no b)
  std::uint32_t widest = 0;      // the widest hidden layer
  PackedMlp(const MlpLayout& l, const T* params) {
    const std::size_t layers = l.sizes.size() - 1;
    w.resize(layers);
    for (std::size_t k = 0; k < layers; ++k) {
      const auto in = static_cast<std::uint32_t>(l.sizes[k]), out = static_cast<std::uint32_t>(l.sizes[k + 1]);
      w[k].pack(params + l.weight_offset[k], 1, in, in, out);
      bias.push_back(params + l.bias_offset[k]);
      if (k + 1 < layers) widest = std::max(widest, out);
    }
    ca = static_cast<std::uint32_t>(l.split > 0 ? l.split : l.sizes[0]);
    cb = static_cast<std::uint32_t>(l.sizes[0]) - ca;
  }
  // Scratch of a block of `rows` rows: two buffers for the hidden layers.
  std::size_t scratch_size(std::int64_t rows) const { return 2 * static_cast<std::size_t>(rows) * widest; }
  // Rows [0, rows) of the MLP on [a | b] (row strides lda, ldb): the hidden layers (ReLU after each)
  // into `scratch`, the last into y (+ residual).
  void run(const T* a, std::size_t lda, const T* b, std::size_t ldb, T* y, std::size_t ldy, const T* residual,
           std::size_t ldr, std::int64_t rows, T* scratch) const {
    cpu::DenseArgs<T> args;
    args.a = a;
    args.lda = lda;
    args.ca = ca;
    args.b = b;
    args.ldb = ldb;
    args.cb = cb;
    for (std::size_t k = 0; k < w.size(); ++k) {
      const bool last = k + 1 == w.size();
      args.w = &w[k];
      args.bias = bias[k];
      args.relu = !last;
      args.residual = last ? residual : nullptr;
      args.ldr = ldr;
      args.y = last ? y : scratch + (k % 2) * static_cast<std::size_t>(rows) * widest;
      args.ldy = last ? ldy : w[k].outputs;
      cpu::dense_rows(args, 0, rows);
      args.a = args.y;
      args.lda = args.ldy;
      args.ca = w[k].outputs;
      args.b = nullptr;
      args.cb = 0;
    }
  }
};

// f(begin, end, scratch) over blocks of rows [0, n) on the OpenMP threads, each thread with
// `scratch_per_block` values of scratch.
template <class T, class F>
void cpu_blocks(std::int64_t n, std::int64_t block, std::size_t scratch_per_block, F f) {
  const std::int64_t blocks = (n + block - 1) / block;
#pragma omp parallel if (blocks > 1)
  {
    std::vector<T> scratch(scratch_per_block);
#pragma omp for schedule(dynamic, 1)
    for (std::int64_t k = 0; k < blocks; ++k) f(k * block, std::min(n, (k + 1) * block), scratch.data());
  }
}

// The node network (see forward) on the CPU; h and h_next: num_nodes × latent, out: output_rows × outputs.
template <class T>
void node_infer_cpu(const NetworkConfig& c, const NetworkLayout& layout, const T* params, const GraphBatch<T>& batch,
                    MatrixView<T> h, MatrixView<T> h_next, MatrixView<T> out) {
  constexpr std::int64_t block = 64;
  const GraphView& g = batch.graph;
  const auto n = static_cast<std::int64_t>(g.num_dst);
  const std::uint32_t L = h.cols;
  const PackedMlp<T> enc(layout.encoder, params);
  cpu_blocks<T>(n, block, enc.scratch_size(block), [&](std::int64_t r0, std::int64_t r1, T* scratch) {
    const std::size_t fi = batch.features.cols;
    enc.run(batch.features.data + r0 * fi, fi, nullptr, 0, h.data + r0 * L, L, nullptr, 0, r1 - r0, scratch);
  });
  for (int l = 0; l < c.layers; ++l) {
    const PackedMlp<T> upd(layout.update[static_cast<std::size_t>(l)], params);
    const std::size_t mean_size = static_cast<std::size_t>(block) * L;
    cpu_blocks<T>(n, block, mean_size + upd.scratch_size(block), [&](std::int64_t r0, std::int64_t r1, T* scratch) {
      // M over the block's rows (eq. 7), then h ← Φ([h, M]) (+ h).
      T* m = scratch;
      cpu::weighted_mean_rows<T>(g.offsets + r0, g.src, batch.edge_weight, h.data, L, m, L, nullptr, 0, r1 - r0);
      const T* hr = h.data + r0 * L;
      upd.run(hr, L, m, L, h_next.data + r0 * L, L, c.residual ? hr : nullptr, L, r1 - r0, scratch + mean_size);
    });
    std::swap(h, h_next);
  }
  const PackedMlp<T> dec(layout.decoder, params);
  const std::uint32_t outs = out.cols;
  cpu_blocks<T>(out.rows, block, dec.scratch_size(block), [&](std::int64_t r0, std::int64_t r1, T* scratch) {
    dec.run(h.data + r0 * L, L, nullptr, 0, out.data + r0 * outs, outs, nullptr, 0, r1 - r0, scratch);
  });
}

}  // namespace

NetworkLayout make_layout(const NetworkConfig& c) {
  NetworkLayout l;
  std::size_t off = 0;
  const int L = c.latent;
  l.encoder = mlp_layout(c.inputs, c.encoder_hidden, L, 0, off, "encoder", l.slices);
  if (c.kind == NetworkConfig::Kind::node) {
    for (int k = 0; k < c.layers; ++k) {
      if (c.message == NetworkConfig::Message::gn)
        l.message.push_back(mlp_layout(2 * L, c.message_hidden, L, L, off, "message." + std::to_string(k), l.slices));
      l.update.push_back(mlp_layout(2 * L, c.update_hidden, L, L, off, "update." + std::to_string(k), l.slices));
    }
  } else {
    for (int k = 0; k < c.layers; ++k) {
      l.message.push_back(mlp_layout(2 * L, c.message_hidden, L, L, off, "message." + std::to_string(k), l.slices));
      if (k + 1 < c.layers)
        l.update.push_back(mlp_layout(2 * L, c.update_hidden, L, L, off, "update." + std::to_string(k), l.slices));
    }
  }
  l.decoder = mlp_layout(L, c.decoder_hidden, c.outputs, 0, off, "decoder", l.slices);
  l.parameter_count = off;
  return l;
}

void check_config(const NetworkConfig& c, const std::string& where) {
  FGN_EXPECTS(c.inputs >= 1 && c.inputs <= 256, where, ": inputs must be 1..256, got ", c.inputs);
  FGN_EXPECTS(c.outputs >= 1 && c.outputs <= 256, where, ": outputs must be 1..256, got ", c.outputs);
  FGN_EXPECTS(c.latent >= 1 && c.latent <= 256, where, ": latent must be 1..256, got ", c.latent);
  FGN_EXPECTS(c.layers >= (c.kind == NetworkConfig::Kind::edge ? 1 : 0) && c.layers <= 16, where,
              ": layers must be ", c.kind == NetworkConfig::Kind::edge ? 1 : 0, "..16, got ", c.layers);
  for (const auto* h : {&c.encoder_hidden, &c.update_hidden, &c.message_hidden, &c.decoder_hidden})
    for (int w : *h) FGN_EXPECTS(w >= 1 && w <= 1024, where, ": hidden widths must be 1..1024, got ", w);
}

std::vector<float> initial_parameters(const NetworkConfig& config, std::uint64_t seed) {
  const NetworkLayout l = make_layout(config);
  std::vector<float> p(l.parameter_count);
  std::mt19937_64 rng(seed);
  for (std::size_t s = 0; s < l.slices.size(); s += 2) {
    const auto& w = l.slices[s];
    const auto& b = l.slices[s + 1];
    const float bound = 1.0f / std::sqrt(static_cast<float>(w.cols));
    std::uniform_real_distribution<float> u(-bound, bound);
    for (std::size_t k = 0; k < static_cast<std::size_t>(w.rows) * w.cols; ++k) p[w.offset + k] = u(rng);
    for (int k = 0; k < b.rows; ++k) p[b.offset + k] = u(rng);
  }
  return p;
}

const char* to_string(NetworkConfig::Message m) {
  switch (m) {
    case NetworkConfig::Message::mean: return "mean";
    case NetworkConfig::Message::gcn: return "gcn";
    case NetworkConfig::Message::gn: return "gn";
    default: return "kernel";
  }
}

bool message_from_string(const std::string& name, NetworkConfig::Message& m) {
  for (auto v : {NetworkConfig::Message::kernel, NetworkConfig::Message::mean, NetworkConfig::Message::gcn,
                 NetworkConfig::Message::gn})
    if (name == to_string(v)) {
      m = v;
      return true;
    }
  return false;
}

bool forward_needs_transpose(const NetworkConfig& config) { return config.message == NetworkConfig::Message::gcn; }

template <class T>
NetworkCache<T>::NetworkCache(MemorySpace space) : wsum(space), ones(space), coef(space) {}

namespace {

// The edges' weights a node network reads, by its message function: the kernel's (the batch's),
// 1 for `mean` (held in cache.ones), GCN's normalisation for `gcn` and the kernel weights normalised
// over each node's in-edges for `gn` (both in cache.coef, made by the forward pass for its batch;
// the backward pass, `fresh` false, reads the forward's).
template <class T>
GraphBatch<T> with_message_weights(Context& ctx, const NetworkConfig& c, const GraphBatch<T>& b, NetworkCache<T>& cache,
                                   bool fresh = true) {
  if (c.kind != NetworkConfig::Kind::node || c.message == NetworkConfig::Message::kernel) return b;
  const std::uint32_t edges = b.graph.num_edges;
  GraphBatch<T> out = b;
  if (c.message == NetworkConfig::Message::mean) {
    if (cache.ones.size() != edges) {
      cache.ones.resize(edges);
      const std::vector<T> ones(edges, T(1));
      cache.ones.copy_from_host(ones.data(), ones.size(), ctx.stream());
      ctx.synchronize();  // the host vector goes out of scope
    }
    out.edge_weight = cache.ones.data();
    return out;
  }
  FGN_EXPECTS(fresh || cache.coef.size() == edges, "network backward: the cache holds another batch's edge weights");
  if (fresh) {
    cache.coef.resize(edges);
    if (c.message == NetworkConfig::Message::gcn) {
      gcn_edge_weights<T>(ctx, b.graph, cache.coef.data());
    } else {
      normalise_edge_weights<T>(ctx, b.graph, b.edge_weight, cache.coef.data());
    }
  }
  out.edge_weight = cache.coef.data();
  return out;
}

// One round's message M (num_nodes × latent) from h, as forward computes it, taking its matrices from
// `slots` in a fixed order (the backward replays it): kernel, mean: [M]; gcn: [h_src, M]; gn: [h_dst,
// h_src, Θ's layers…, M]. `b.edge_weight` holds the message's weights (with_message_weights).
template <class T>
struct MessagePass {
  NetworkConfig::Message kind;
  std::optional<MlpPass<T>> theta;  // gn
  Matrix<T>* h_dst = nullptr;       // gn: h[dst_e] per edge
  Matrix<T>* h_src = nullptr;       // gcn, gn: h[src_e] per edge
  Matrix<T>* m = nullptr;

  MessagePass(const NetworkConfig& c, const NetworkLayout& layout, const T* params, int l) : kind(c.message) {
    if (kind == NetworkConfig::Message::gn) theta.emplace(MlpPass<T>{layout.message[static_cast<std::size_t>(l)], params, {}});
  }

  // Forward (or, replay: only takes the slots, computes nothing).
  MatrixView<const T> run(Context& ctx, Slots<T>& slots, const GraphBatch<T>& b, MatrixView<const T> h, T* wsum,
                          bool replay) {
    const GraphView& g = b.graph;
    const std::uint32_t n = g.num_dst, E = g.num_edges, L = h.cols;
    switch (kind) {
      case NetworkConfig::Message::kernel:
      case NetworkConfig::Message::mean:
        m = &slots.get(n, L);
        if (!replay) weighted_mean_forward<T>(ctx, g, b.edge_weight, h, m->view(), wsum);
        break;
      case NetworkConfig::Message::gcn:
        h_src = &slots.get(E, L);
        m = &slots.get(n, L);
        if (!replay) {
          gather_src_forward<T>(ctx, g, h, h_src->view());
          segment_sum_forward<T>(ctx, g, cview(*h_src), m->view(), b.edge_weight);
        }
        break;
      case NetworkConfig::Message::gn: {
        h_dst = &slots.get(E, L);
        h_src = &slots.get(E, L);
        if (!replay) {
          segment_sum_backward<T>(ctx, g, h, h_dst->view());  // the gather of h[dst_e]
          gather_src_forward<T>(ctx, g, h, h_src->view());
        }
        MatrixView<const T> mm;
        if (replay) {
          for (std::size_t k = 0; k + 1 < theta->layout.sizes.size(); ++k)
            theta->act.push_back(&slots.get(E, static_cast<std::uint32_t>(theta->layout.sizes[k + 1])));
          mm = cview(*theta->act.back());
        } else {
          mm = theta->forward(ctx, slots, cview(*h_dst), cview(*h_src));
        }
        m = &slots.get(n, L);
        if (!replay) segment_sum_forward<T>(ctx, g, mm, m->view(), b.edge_weight);
        break;
      }
    }
    return cview(*m);
  }

  // Given dM, accumulates Θ's parameter gradients (gn) and adds the gradient with respect to h into dh.
  void backward(Context& ctx, Slots<T>& scratch, const GraphBatch<T>& b, const T* wsum, MatrixView<const T> dm,
                T* grad, MatrixView<T> dh) {
    const GraphView& g = b.graph;
    const std::uint32_t n = g.num_dst, E = g.num_edges, L = dm.cols;
    switch (kind) {
      case NetworkConfig::Message::kernel:
      case NetworkConfig::Message::mean:
        weighted_mean_backward<T>(ctx, g, b.edge_weight, wsum, dm, dh);
        break;
      case NetworkConfig::Message::gcn: {
        Matrix<T>& dhs = scratch.get(E, L);
        segment_sum_backward<T>(ctx, g, dm, dhs.view(), b.edge_weight);
        gather_src_backward<T>(ctx, g, cview(dhs), dh);
        break;
      }
      case NetworkConfig::Message::gn: {
        Matrix<T>& dmm = scratch.get(E, L);
        segment_sum_backward<T>(ctx, g, dm, dmm.view(), b.edge_weight);
        Matrix<T>& dhd = scratch.get(E, L);
        Matrix<T>& dhs = scratch.get(E, L);
        theta->backward(ctx, scratch, cview(*h_dst), cview(*h_src), cview(dmm), grad, dhd.view(), dhs.view());
        gather_src_backward<T>(ctx, g, cview(dhs), dh);
        Matrix<T>& from_dst = scratch.get(n, L);
        segment_sum_forward<T>(ctx, g, cview(dhd), from_dst.view());
        add_inplace<T>(ctx, dh, cview(from_dst));
        break;
      }
    }
  }
};

}  // namespace

template <class T>
Network<T>::Network(const NetworkConfig& config, MemorySpace space)
    : config_(config), layout_(make_layout(config)), space_(space) {
  check_config(config, "network");
}

template <class T>
void Network<T>::forward(Context& ctx, const T* params, const GraphBatch<T>& batch, Matrix<T>& out,
                         NetworkCache<T>* cache_ptr) const {
  FGN_EXPECTS(cache_ptr != nullptr, "Network::forward needs a cache (it holds the activations)");
  NetworkCache<T>& cache = *cache_ptr;
  const GraphBatch<T> b = with_message_weights(ctx, config_, batch, cache);
  Slots<T> slots{cache, space_};
  const GraphView& g = b.graph;
  const auto L = static_cast<std::uint32_t>(config_.latent);
  const auto outs = static_cast<std::uint32_t>(config_.outputs);
  FGN_EXPECTS(b.features.cols == static_cast<std::uint32_t>(config_.inputs), "network: ", b.features.cols,
              " input features, the configuration has ", config_.inputs);
  if (config_.kind == NetworkConfig::Kind::node) {
    const std::uint32_t n = g.num_dst;
    FGN_EXPECTS(b.features.rows == n && g.num_src == n && b.output_rows <= n,
                "node network: features, graph nodes and output rows disagree");
    MlpPass<T> enc{layout_.encoder, params, {}};
    MatrixView<const T> h = enc.forward(ctx, slots, b.features, {});
    cache.wsum.resize(n);
    for (int l = 0; l < config_.layers; ++l) {
      MessagePass<T> msg(config_, layout_, params, l);
      const MatrixView<const T> m = msg.run(ctx, slots, b, h, cache.wsum.data(), false);
      MlpPass<T> upd{layout_.update[static_cast<std::size_t>(l)], params, {}};
      h = upd.forward(ctx, slots, h, m, config_.residual ? h : MatrixView<const T>{});  // h (+) Φ([h, m])
    }
    MlpPass<T> dec{layout_.decoder, params, {}};
    const MatrixView<const T> y = dec.forward(ctx, slots, prefix(h, b.output_rows), {});
    out.resize(b.output_rows, outs);
    MlpPass<T>::copy_into(ctx, y, out.view());
    return;
  }
  // Edge network.
  const std::uint32_t n = g.num_dst, E = g.num_edges;
  FGN_EXPECTS(b.features.rows == E && g.num_src == n, "edge network: edge features and graph disagree");
  MlpPass<T> enc{layout_.encoder, params, {}};
  MatrixView<const T> e = enc.forward(ctx, slots, b.features, {});
  Matrix<T>& h0 = slots.get(n, L);
  segment_sum_forward<T>(ctx, g, e, h0.view());
  MatrixView<const T> h = cview(h0);
  for (int l = 0; l < config_.layers; ++l) {
    Matrix<T>& hs = slots.get(E, L);
    gather_src_forward<T>(ctx, g, h, hs.view());
    MlpPass<T> msg{layout_.message[static_cast<std::size_t>(l)], params, {}};
    const MatrixView<const T> m = msg.forward(ctx, slots, e, cview(hs));
    if (l + 1 < config_.layers) {
      Matrix<T>& msum = slots.get(n, L);
      segment_sum_forward<T>(ctx, g, m, msum.view());
      MlpPass<T> upd{layout_.update[static_cast<std::size_t>(l)], params, {}};
      h = upd.forward(ctx, slots, h, cview(msum), config_.residual ? h : MatrixView<const T>{});
    }
    if (config_.residual) {
      Matrix<T>& en = slots.get(E, L);
      add<T>(ctx, e, m, en.view());
      e = cview(en);
    } else {
      e = m;
    }
  }
  MlpPass<T> dec{layout_.decoder, params, {}};
  const MatrixView<const T> u = dec.forward(ctx, slots, e, {});
  out.resize(n, outs);
  segment_sum_forward<T>(ctx, g, u, out.view());
}

template <class T>
void Network<T>::infer(Context& ctx, const T* params, const GraphBatch<T>& batch, Matrix<T>& out,
                       NetworkCache<T>& cache) const {
  const bool averages_nodes =
      config_.message == NetworkConfig::Message::kernel || config_.message == NetworkConfig::Message::mean;
  if (ctx.is_cuda() || config_.kind != NetworkConfig::Kind::node || !averages_nodes) {
    forward(ctx, params, batch, out, &cache);
    return;
  }
  const GraphBatch<T> b = with_message_weights(ctx, config_, batch, cache);
  const GraphView& g = b.graph;
  const std::uint32_t n = g.num_dst;
  FGN_EXPECTS(b.features.cols == static_cast<std::uint32_t>(config_.inputs), "network: ", b.features.cols,
              " input features, the configuration has ", config_.inputs);
  FGN_EXPECTS(b.features.rows == n && g.num_src == n && b.output_rows <= n,
              "node network: features, graph nodes and output rows disagree");
  FGN_EXPECTS(b.features.data != nullptr || b.features.size() == 0, "network: the features have no data");
  FGN_EXPECTS(g.num_edges == 0 || (g.offsets && g.src && b.edge_weight), "node network: the graph has no edges' data");
  Slots<T> slots{cache, space_};
  const auto L = static_cast<std::uint32_t>(config_.latent);
  Matrix<T>& h = slots.get(n, L);
  Matrix<T>& h_next = slots.get(config_.layers > 0 ? n : 0, L);
  out.resize(b.output_rows, static_cast<std::uint32_t>(config_.outputs));
  node_infer_cpu<T>(config_, layout_, params, b, h.view(), h_next.view(), out.view());
}

template <class T>
void Network<T>::backward(Context& ctx, const T* params, const GraphBatch<T>& batch, NetworkCache<T>& cache,
                          MatrixView<const T> dout, T* grad) const {
  const GraphBatch<T> b = with_message_weights(ctx, config_, batch, cache, false);
  // The forward's matrices are re-identified by running the same slot sequence; backward's scratch
  // comes after them.
  Slots<T> fwd{cache, space_};
  const GraphView& g = b.graph;
  const auto L = static_cast<std::uint32_t>(config_.latent);
  if (config_.kind == NetworkConfig::Kind::node) {
    const std::uint32_t n = g.num_dst;
    // Replay the forward's slot order to find the activations.
    MlpPass<T> enc{layout_.encoder, params, {}};
    for (std::size_t k = 0; k + 1 < layout_.encoder.sizes.size(); ++k)
      enc.act.push_back(&fwd.get(n, static_cast<std::uint32_t>(layout_.encoder.sizes[k + 1])));
    std::vector<MatrixView<const T>> hs{cview(*enc.act.back())};
    std::vector<MessagePass<T>> msgs;
    std::vector<MlpPass<T>> upds;
    for (int l = 0; l < config_.layers; ++l) {
      msgs.emplace_back(config_, layout_, params, l);
      msgs.back().run(ctx, fwd, b, hs.back(), nullptr, true);
      MlpPass<T> upd{layout_.update[static_cast<std::size_t>(l)], params, {}};
      for (std::size_t k = 0; k + 1 < upd.layout.sizes.size(); ++k)
        upd.act.push_back(&fwd.get(n, static_cast<std::uint32_t>(upd.layout.sizes[k + 1])));
      upds.push_back(upd);
      hs.push_back(cview(*upd.act.back()));  // h (+) Φ: the residual is added in the last layer
    }
    MlpPass<T> dec{layout_.decoder, params, {}};
    for (std::size_t k = 0; k + 1 < layout_.decoder.sizes.size(); ++k)
      dec.act.push_back(&fwd.get(b.output_rows, static_cast<std::uint32_t>(layout_.decoder.sizes[k + 1])));
    Slots<T> scratch = fwd;  // continues after the forward's slots

    Matrix<T>* dh = &scratch.get(n, L);
    zero(ctx, dh->view());
    dec.backward(ctx, scratch, prefix(hs.back(), b.output_rows), {}, dout, grad, prefix(dh->view(), b.output_rows),
                 {});
    for (int l = config_.layers; l-- > 0;) {
      const MatrixView<const T> h_in = hs[static_cast<std::size_t>(l)];
      Matrix<T>& dprev = scratch.get(n, L);
      Matrix<T>& dm = scratch.get(n, L);
      MessagePass<T>& msg = msgs[static_cast<std::size_t>(l)];
      upds[static_cast<std::size_t>(l)].backward(ctx, scratch, h_in, cview(*msg.m), cview(*dh), grad, dprev.view(),
                                                 dm.view());
      if (config_.residual) add_inplace<T>(ctx, dprev.view(), cview(*dh));
      msg.backward(ctx, scratch, b, cache.wsum.data(), cview(dm), grad, dprev.view());
      dh = &dprev;
    }
    enc.backward(ctx, scratch, b.features, {}, cview(*dh), grad, {}, {});
    return;
  }
  // Edge network: replay the forward's slots.
  const std::uint32_t n = g.num_dst, E = g.num_edges;
  MlpPass<T> enc{layout_.encoder, params, {}};
  for (std::size_t k = 0; k + 1 < layout_.encoder.sizes.size(); ++k)
    enc.act.push_back(&fwd.get(E, static_cast<std::uint32_t>(layout_.encoder.sizes[k + 1])));
  std::vector<MatrixView<const T>> es{cview(*enc.act.back())};
  std::vector<MatrixView<const T>> hvs{cview(fwd.get(n, L))};
  struct LayerState {
    Matrix<T>* hs;
    MlpPass<T> msg;
    Matrix<T>* msum = nullptr;
    MlpPass<T> upd;
  };
  std::vector<LayerState> st;
  for (int l = 0; l < config_.layers; ++l) {
    Matrix<T>* hsrc = &fwd.get(E, L);
    MlpPass<T> msg{layout_.message[static_cast<std::size_t>(l)], params, {}};
    for (std::size_t k = 0; k + 1 < msg.layout.sizes.size(); ++k)
      msg.act.push_back(&fwd.get(E, static_cast<std::uint32_t>(msg.layout.sizes[k + 1])));
    Matrix<T>* msum = nullptr;
    const MlpLayout& ulay = l + 1 < config_.layers ? layout_.update[static_cast<std::size_t>(l)] : layout_.decoder;
    MlpPass<T> upd{ulay, params, {}};
    if (l + 1 < config_.layers) {
      msum = &fwd.get(n, L);
      for (std::size_t k = 0; k + 1 < upd.layout.sizes.size(); ++k)
        upd.act.push_back(&fwd.get(n, static_cast<std::uint32_t>(upd.layout.sizes[k + 1])));
      hvs.push_back(cview(*upd.act.back()));  // h (+) Φ: the residual is added in the last layer
    }
    es.push_back(config_.residual ? cview(fwd.get(E, L)) : cview(*msg.act.back()));
    st.push_back({hsrc, msg, msum, upd});
  }
  MlpPass<T> dec{layout_.decoder, params, {}};
  for (std::size_t k = 0; k + 1 < layout_.decoder.sizes.size(); ++k)
    dec.act.push_back(&fwd.get(E, static_cast<std::uint32_t>(layout_.decoder.sizes[k + 1])));
  Slots<T> scratch = fwd;

  const auto outs = static_cast<std::uint32_t>(config_.outputs);
  Matrix<T>& du = scratch.get(E, outs);
  segment_sum_backward<T>(ctx, g, dout, du.view());
  Matrix<T>* de = &scratch.get(E, L);
  dec.backward(ctx, scratch, es.back(), {}, cview(du), grad, de->view(), {});
  Matrix<T>* dh_next = nullptr;  // gradient of h_{l+1}
  for (int l = config_.layers; l-- > 0;) {
    LayerState& s = st[static_cast<std::size_t>(l)];
    const MatrixView<const T> e_in = es[static_cast<std::size_t>(l)];
    const MatrixView<const T> h_in = hvs[static_cast<std::size_t>(l)];
    Matrix<T>& dm = scratch.get(E, L);
    MlpPass<T>::copy_into(ctx, cview(*de), dm.view());
    Matrix<T>& dh = scratch.get(n, L);
    zero(ctx, dh.view());
    if (dh_next != nullptr) {  // h_{l+1} = h_l (+) Φ([h_l, Σ m_l])
      Matrix<T>& dmsum = scratch.get(n, L);
      s.upd.backward(ctx, scratch, h_in, cview(*s.msum), cview(*dh_next), grad, dh.view(), dmsum.view());
      if (config_.residual) add_inplace<T>(ctx, dh.view(), cview(*dh_next));
      Matrix<T>& dm_from_sum = scratch.get(E, L);
      segment_sum_backward<T>(ctx, g, cview(dmsum), dm_from_sum.view());
      add_inplace<T>(ctx, dm.view(), cview(dm_from_sum));
    }
    // m_l = Θ([e_l, h_src]); e_{l+1} = e_l (+) m_l
    Matrix<T>& de_prev = scratch.get(E, L);
    Matrix<T>& dhs = scratch.get(E, L);
    s.msg.backward(ctx, scratch, e_in, cview(*s.hs), cview(dm), grad, de_prev.view(), dhs.view());
    if (config_.residual) add_inplace<T>(ctx, de_prev.view(), cview(*de));
    gather_src_backward<T>(ctx, g, cview(dhs), dh.view());
    de = &de_prev;
    dh_next = &dh;
  }
  // h_0 = Σ e_0 over in-edges
  Matrix<T>& de_from_h = scratch.get(E, L);
  segment_sum_backward<T>(ctx, g, cview(*dh_next), de_from_h.view());
  add_inplace<T>(ctx, de->view(), cview(de_from_h));
  enc.backward(ctx, scratch, b.features, {}, cview(*de), grad, {}, {});
}

template struct NetworkCache<float>;
template struct NetworkCache<double>;
template class Network<float>;
template class Network<double>;

}  // namespace fgn::nn
