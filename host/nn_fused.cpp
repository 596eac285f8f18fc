// Fused node-network inference (fgn/nn/fused.hpp): configuration checks and the kernel sequence.
#include "fgn/nn/fused.hpp"

#include "fgn/detail/nn_fused_cuda.hpp"
#include "fgn/detail/runtime.hpp"
#include "fgn/error.hpp"

namespace fgn::nn {

namespace {

namespace dc = detail::cuda;

constexpr std::size_t smem_limit = 48 * 1024;  // without opting in to larger dynamic shared memory

bool one_hidden(const MlpLayout& m) { return m.sizes.size() == 3 && m.sizes[1] <= 64; }

dc::FusedMlp fused_mlp(const MlpLayout& m, const float* params) {
  dc::FusedMlp f;
  f.in = m.sizes[0];
  f.hidden = m.sizes[1];
  f.out = m.sizes[2];
  if (params) {  // null: the sizes alone (for the shared-memory checks)
    f.w1 = params + m.weight_offset[0];
    f.b1 = params + m.bias_offset[0];
    f.w2 = params + m.weight_offset[1];
    f.b2 = params + m.bias_offset[1];
  }
  return f;
}

// The checks of fused_inference_supported on a layout already made (no allocation: run every step).
bool supported(const NetworkConfig& c, const NetworkLayout& l) {
  if (c.kind != NetworkConfig::Kind::node || c.latent != dc::fused_latent || c.layers < 1) return false;
  if (c.message != NetworkConfig::Message::kernel) return false;  // the fused kernels read the graph's weights
  if (c.inputs < 1 || c.inputs > dc::fused_max_inputs || c.outputs < 1 || c.outputs > dc::fused_max_outputs)
    return false;
  if (!one_hidden(l.encoder) || !one_hidden(l.decoder)) return false;
  for (const MlpLayout& u : l.update)
    if (!one_hidden(u)) return false;
  const float* none = nullptr;
  const dc::FusedMlp enc = fused_mlp(l.encoder, none), dec = fused_mlp(l.decoder, none);
  if (dc::fused_encoder_smem(enc) > smem_limit) return false;
  for (const MlpLayout& u : l.update)
    if (dc::fused_layer_smem(fused_mlp(u, none), &dec) > smem_limit) return false;
  return true;
}

}  // namespace

bool fused_inference_supported(const NetworkConfig& c) { return supported(c, make_layout(c)); }

void fused_node_forward(Context& ctx, const NetworkConfig& config, const NetworkLayout& layout, const float* params,
                        const GraphBatch<float>& b, Matrix<float>& out, Buffer<float>& scratch) {
  FGN_EXPECTS(ctx.is_cuda(), "fused inference runs on the CUDA backend");
  FGN_EXPECTS(supported(config, layout), "fused inference does not support this network configuration");
  const GraphView& g = b.graph;
  const std::uint32_t n = g.num_dst;
  FGN_EXPECTS(b.features.rows == n && g.num_src == n && b.output_rows <= n &&
                  b.features.cols == static_cast<std::uint32_t>(config.inputs),
              "fused inference: features, graph nodes and output rows disagree");
  out.resize(b.output_rows, static_cast<std::uint32_t>(config.outputs));
  const std::size_t L = dc::fused_latent;
  scratch.resize(std::max<std::size_t>(1, 2 * L * n));
  float* h0 = scratch.data();
  float* h1 = scratch.data() + L * n;
  // (Unused in a build without CUDA, where the calls below throw.)
  [[maybe_unused]] const dc::FusedMlp enc = fused_mlp(layout.encoder, params), dec = fused_mlp(layout.decoder, params);
  FGN_CUDA_CALL(dc::fused_encoder(ctx, enc, b.features.data, n, h0));
  for (int l = 0; l < config.layers; ++l) {
    [[maybe_unused]] const bool last = l + 1 == config.layers;
    [[maybe_unused]] const dc::FusedMlp upd = fused_mlp(layout.update[static_cast<std::size_t>(l)], params);
    FGN_CUDA_CALL(dc::fused_layer(ctx, upd, last ? &dec : nullptr, config.residual, n, b.output_rows, g.offsets, g.src,
                                  b.edge_weight, h0, h1, out.data()));
    std::swap(h0, h1);
  }
}

}  // namespace fgn::nn
