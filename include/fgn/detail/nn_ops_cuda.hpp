// CUDA entry points of the graph-network operations (cuda/nn_ops_cuda.cu), float only. host/nn_ops.cpp
// checks shapes and calls these through FGN_CUDA_CALL; each only enqueues work on the context's stream.
// Null output pointers skip that output, as in fgn/nn/ops.hpp.
#pragma once

#include <cstddef>
#include <cstdint>

#include "fgn/context.hpp"
#include "fgn/detail/nn_edge_weights.hpp"
#include "fgn/nn/tensor.hpp"

namespace fgn::detail::cuda {

// y = [a | b] wᵀ + bias (b may have 0 columns: a plain dense layer); w: y.cols × (a.cols + b.cols).
// relu: y = max(·, 0), and then residual (y's shape, or null) added, as the results are stored.
void nn_linear_forward(Context& ctx, nn::MatrixView<const float> a, nn::MatrixView<const float> b,
                       nn::MatrixView<const float> w, const float* bias, nn::MatrixView<float> y, bool relu = false,
                       const float* residual = nullptr);
// da = dy w_a (=), db = dy w_b (=), dw += dyᵀ [a | b], dbias += Σ_rows dy; any output may be null.
void nn_linear_backward(Context& ctx, nn::MatrixView<const float> a, nn::MatrixView<const float> b,
                        nn::MatrixView<const float> w, nn::MatrixView<const float> dy, nn::MatrixView<float> da,
                        nn::MatrixView<float> db, nn::MatrixView<float> dw, float* dbias);

void nn_relu_forward(Context& ctx, const float* x, float* y, std::size_t n);
void nn_relu_backward(Context& ctx, const float* y, const float* dy, float* dx, std::size_t n);
void nn_add(Context& ctx, const float* a, const float* b, float* y, std::size_t n);
void nn_add_inplace(Context& ctx, float* y, const float* x, std::size_t n);

void nn_weighted_mean_forward(Context& ctx, const nn::GraphView& g, const float* w, nn::MatrixView<const float> x,
                              nn::MatrixView<float> m, float* wsum);
void nn_weighted_mean_backward(Context& ctx, const nn::GraphView& g, const float* w, const float* wsum,
                               nn::MatrixView<const float> dm, nn::MatrixView<float> dx);
void nn_gather_src_forward(Context& ctx, const nn::GraphView& g, nn::MatrixView<const float> x,
                           nn::MatrixView<float> y);
void nn_gather_src_backward(Context& ctx, const nn::GraphView& g, nn::MatrixView<const float> dy,
                            nn::MatrixView<float> dx);
// w: per-edge weights, or null (all 1).
void nn_segment_sum_forward(Context& ctx, const nn::GraphView& g, nn::MatrixView<const float> x,
                            nn::MatrixView<float> y, const float* w);
void nn_segment_sum_backward(Context& ctx, const nn::GraphView& g, nn::MatrixView<const float> dy,
                             nn::MatrixView<float> dx, const float* w);
// The message functions' edge constants: op over the edges, and over the destination rows.
void nn_gcn_edge_weights(Context& ctx, const nn_weights::GcnWeightOp<float>& op, std::uint32_t num_edges);
void nn_normalise_edge_weights(Context& ctx, const nn_weights::NormaliseWeightsOp<float>& op, std::uint32_t num_dst);

// loss: device double (may be null); dy may be null.
void nn_mse_loss(Context& ctx, nn::MatrixView<const float> y, nn::MatrixView<const float> t,
                 const std::uint8_t* mask, nn::MatrixView<float> dy, double* loss);

// bias1 = 1 − β1ᵗ, bias2 = 1 − β2ᵗ, computed by the caller.
void nn_adam_step(Context& ctx, float* p, const float* g, float* m, float* v, std::size_t n, float lr, float beta1,
                  float beta2, float eps, float bias1, float bias2);

}  // namespace fgn::detail::cuda
