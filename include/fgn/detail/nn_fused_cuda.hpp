// CUDA entry points of the fused node-network inference (cuda/nn_fused_cuda.cu; fgn/nn/fused.hpp
// describes the method). host/nn_fused.cpp checks the configuration and calls these.
#pragma once

#include <cstddef>
#include <cstdint>

#include "fgn/context.hpp"

namespace fgn::detail::cuda {

// One MLP with one hidden layer: hidden = relu(W1 x + b1), y = W2 hidden + b2; W row-major (out, in).
struct FusedMlp {
  const float* w1 = nullptr;
  const float* b1 = nullptr;
  const float* w2 = nullptr;
  const float* b2 = nullptr;
  int in = 0, hidden = 0, out = 0;
};

inline constexpr int fused_latent = 64;
inline constexpr int fused_max_inputs = 16;
inline constexpr int fused_max_outputs = 4;
inline constexpr int fused_warps = 8;  // nodes per block at a time

inline constexpr int fused_encoder_scratch = fused_max_inputs + fused_latent;  // per warp: input, hidden
inline constexpr int fused_layer_scratch = 4 * fused_latent;                  // per warp: [h | M], hidden, h_new

// Floats of one MLP's weights and biases.
inline std::size_t fused_mlp_floats(const FusedMlp& m) {
  return static_cast<std::size_t>(m.in) * m.hidden + m.hidden + static_cast<std::size_t>(m.hidden) * m.out + m.out;
}
// Shared memory (bytes) of the two kernels for these MLPs.
inline std::size_t fused_encoder_smem(const FusedMlp& enc) {
  return sizeof(float) * (fused_mlp_floats(enc) + static_cast<std::size_t>(fused_warps) * fused_encoder_scratch);
}
inline std::size_t fused_layer_smem(const FusedMlp& upd, const FusedMlp* dec) {
  return sizeof(float) * (fused_mlp_floats(upd) + (dec ? fused_mlp_floats(*dec) : 0) +
                          static_cast<std::size_t>(fused_warps) * fused_layer_scratch);
}

// h (n × 64) = encoder(features (n × enc.in)).
void fused_encoder(Context& ctx, const FusedMlp& enc, const float* features, std::uint32_t n, float* h);
// One message-passing layer over the in-edges (offsets, src, weight) of the nodes: h_out = h +
// Φ([h, M]) (residual) or Φ([h, M]); with `dec`, only the first `rows` nodes are visited and
// out (rows × dec->out) = decoder(h_out) is written instead of h_out.
void fused_layer(Context& ctx, const FusedMlp& upd, const FusedMlp* dec, bool residual, std::uint32_t n,
                 std::uint32_t rows, const std::uint32_t* offsets, const std::uint32_t* src, const float* weight,
                 const float* h, float* h_out, float* out);

}  // namespace fgn::detail::cuda
