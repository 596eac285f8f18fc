// Fused GPU inference of the node-focused network (advection and pressure nets, paper eqs. 5–9):
// the encoder in one kernel, then per message-passing layer one kernel that walks each node's
// in-edges for the kernel-weighted mean M_i = Σ_j W_ij h_j / Σ_j W_ij (eqs. 6–7) and evaluates the
// update MLP Φ([h_i, M_i]) (eq. 8) on the spot, with the decoder (eq. 9) fused into the last layer,
// which only visits the decoded rows. A warp per node, the MLP weights in shared memory; no edge or
// hidden activations are written to memory. Same output as Network<float>::forward up to float
// rounding (tests/test_nn_fused.cpp).
#pragma once

#include "fgn/buffer.hpp"
#include "fgn/context.hpp"
#include "fgn/nn/networks.hpp"
#include "fgn/nn/tensor.hpp"

namespace fgn::nn {

// Whether the fused path runs this configuration: a node network with one hidden layer in each MLP,
// latent width 64, hidden widths ≤ 64, at most 16 inputs and 4 outputs, weights that fit the
// 48 KB of shared memory of a block.
bool fused_inference_supported(const NetworkConfig& config);

// out (batch.output_rows × outputs) = the network's prediction. `scratch` holds two num_nodes × 64
// embeddings. The context must be a CUDA one.
void fused_node_forward(Context& ctx, const NetworkConfig& config, const NetworkLayout& layout, const float* params,
                        const GraphBatch<float>& batch, Matrix<float>& out, Buffer<float>& scratch);

}  // namespace fgn::nn
