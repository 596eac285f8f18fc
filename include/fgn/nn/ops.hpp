// The operations the graph networks are composed of, each with a forward and a hand-written backward
// (no autograd): dense layers, ReLU, the kernel-weighted mean of the node-focused network (paper
// eq. 7), gathers and (weighted) segment sums of the edge-focused network (eqs. 11–13, 17) and of the
// node network's other message functions (Table 3), a residual add, the MSE loss (eq. 27) and the
// Adam update.
//
// Conventions
//  - Row-major matrices (nn/tensor.hpp); rows are nodes or edges, columns features.
//  - Scalar type T: float on both backends; double on the CPU backend only (gradient checks). A
//    double operation on a CUDA context throws fgn::Error.
//  - Operations are enqueued on the context's stream and never synchronise.
//  - Backward functions *accumulate* (+=) into parameter gradients (dw, db) and into gradients of
//    inputs that several consumers share (marked "+="); other outputs are overwritten ("=").
//    A null data pointer skips that output.
//  - Results are deterministic: on the GPU no floating-point atomics are used (reductions over rows
//    go through per-block partials summed in block order; gradients flowing back along edges are
//    gathered through the graph's transpose), so a rerun gives bit-identical numbers.
//  - Shapes are checked (fgn::Error naming the operation and the shapes).
#pragma once

#include <cstddef>
#include <cstdint>

#include "fgn/context.hpp"
#include "fgn/nn/tensor.hpp"

namespace fgn::nn {

// y = x wᵀ + b, with x: n × in, w: out × in, b: out (may be null: no bias), y: n × out. With relu,
// y = max(x wᵀ + b, 0), as relu_forward would make it; with a residual r (n × out, not overlapping
// y), r is added last, y = (x wᵀ + b) + r, as add would make it. On the GPU both in the same kernel.
template <class T>
void linear_forward(Context& ctx, MatrixView<const T> x, MatrixView<const T> w, const T* b, MatrixView<T> y,
                    bool relu = false, MatrixView<const T> residual = {});
// dx = dy w (=); dw += dyᵀ x; db += Σ_rows dy.
template <class T>
void linear_backward(Context& ctx, MatrixView<const T> x, MatrixView<const T> w, MatrixView<const T> dy,
                     MatrixView<T> dx, MatrixView<T> dw, T* db);

// A dense layer on the concatenation [a | b] without forming it: y = a w_aᵀ + b w_bᵀ + bias with
// w = [w_a | w_b] of shape out × (ca + cb) (a: n × ca, b: n × cb).
template <class T>
void linear2_forward(Context& ctx, MatrixView<const T> a, MatrixView<const T> b, MatrixView<const T> w,
                     const T* bias, MatrixView<T> y, bool relu = false, MatrixView<const T> residual = {});
// da = dy w_a (=), db = dy w_b (=), dw += dyᵀ [a | b], dbias += Σ_rows dy.
template <class T>
void linear2_backward(Context& ctx, MatrixView<const T> a, MatrixView<const T> b, MatrixView<const T> w,
                      MatrixView<const T> dy, MatrixView<T> da, MatrixView<T> db, MatrixView<T> dw, T* dbias);

// y = max(x, 0) (y may alias x); backward from the output: dx = dy where y > 0, else 0 (dx may alias dy).
template <class T>
void relu_forward(Context& ctx, MatrixView<const T> x, MatrixView<T> y);
template <class T>
void relu_backward(Context& ctx, MatrixView<const T> y, MatrixView<const T> dy, MatrixView<T> dx);

// y = a + b (y may alias a or b).
template <class T>
void add(Context& ctx, MatrixView<const T> a, MatrixView<const T> b, MatrixView<T> y);
// y += x.
template <class T>
void add_inplace(Context& ctx, MatrixView<T> y, MatrixView<const T> x);

// Kernel-weighted mean over the in-edges of each destination node (paper eq. 7):
//   m_i = Σ_e w_e x[src_e] / Σ_e w_e, and m_i = 0 when Σ_e w_e = 0 (no neighbours);
// x: num_src × c, m: num_dst × c, w: num_edges, wsum (output, num_dst): Σ_e w_e per node.
template <class T>
void weighted_mean_forward(Context& ctx, const GraphView& g, const T* w, MatrixView<const T> x, MatrixView<T> m,
                           T* wsum);
// dx[j] += Σ_{e from j} (w_e / wsum[dst_e]) dm[dst_e].
template <class T>
void weighted_mean_backward(Context& ctx, const GraphView& g, const T* w, const T* wsum, MatrixView<const T> dm,
                            MatrixView<T> dx);

// y[e] = x[src_e] (x: num_src × c, y: num_edges × c); backward dx[j] += Σ_{e from j} dy[e].
template <class T>
void gather_src_forward(Context& ctx, const GraphView& g, MatrixView<const T> x, MatrixView<T> y);
template <class T>
void gather_src_backward(Context& ctx, const GraphView& g, MatrixView<const T> dy, MatrixView<T> dx);

// y_i = Σ_{e into i} x[e] (x: num_edges × c, y: num_dst × c); backward dx[e] = dy[dst_e] (=). With
// per-edge weights w (num_edges; null: all 1): y_i = Σ_{e into i} w_e x[e], dx[e] = w_e dy[dst_e].
// (The backward without weights is also the gather of destination rows, x[dst_e], and the forward
// that gather's backward.)
template <class T>
void segment_sum_forward(Context& ctx, const GraphView& g, MatrixView<const T> x, MatrixView<T> y,
                         const T* w = nullptr);
template <class T>
void segment_sum_backward(Context& ctx, const GraphView& g, MatrixView<const T> dy, MatrixView<T> dx,
                          const T* w = nullptr);

// Per-edge constants of the message functions (detail/nn_edge_weights.hpp; no gradient flows into
// them), a: num_edges (=):
//  GCN's symmetric normalisation a_e = 1/sqrt((d_in(dst_e) + 1)(d_out(src_e) + 1));
template <class T>
void gcn_edge_weights(Context& ctx, const GraphView& g, T* a);
//  the weights of a weighted mean over each node's in-edges, a_e = w_e / Σ_{e' into dst_e} w_e' (0 where
//  that sum is 0).
template <class T>
void normalise_edge_weights(Context& ctx, const GraphView& g, const T* w, T* a);

// Mean squared error over the rows r with mask[r] != 0 (all rows when mask is null) and all columns:
//   L = Σ (y − t)² / (count · cols),  dy = 2 (y − t) / (count · cols) on those rows, 0 elsewhere (=).
// L is written to *loss, a double in the context's memory space (device memory on the GPU: read it
// after synchronising); count = 0 gives L = 0 and dy = 0.
template <class T>
void mse_loss(Context& ctx, MatrixView<const T> y, MatrixView<const T> t, const std::uint8_t* mask, MatrixView<T> dy,
              double* loss);

// One Adam step (Kingma & Ba 2015) on n parameters, t = the step number starting at 1:
//   m = β1 m + (1−β1) g;  v = β2 v + (1−β2) g²;  p −= lr · (m / (1−β1ᵗ)) / (sqrt(v / (1−β2ᵗ)) + ε).
void adam_step(Context& ctx, float* p, const float* g, float* m, float* v, std::size_t n, float lr, float beta1,
               float beta2, float eps, int t);

// Builds the transpose of a graph on the host: t_offsets (num_src + 1) and t_edges (num_edges),
// edges of each source in increasing edge order. (Device graphs: copy the result over.)
void build_transpose(std::uint32_t num_src, std::uint32_t num_edges, const std::uint32_t* src,
                     std::uint32_t* t_offsets, std::uint32_t* t_edges);

}  // namespace fgn::nn
