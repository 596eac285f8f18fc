// Per-edge constants of the node network's message functions (nn/networks.hpp, paper Table 3),
// computed from the graph alone on either backend (nn::gcn_edge_weights, nn::normalise_edge_weights).
// Each formula is written once here for the CPU loop and the CUDA kernel.
#pragma once

#include <cmath>
#include <cstdint>

#include "fgn/config.hpp"

namespace fgn::detail::nn_weights {

// GCN's symmetric normalisation (Kipf & Welling 2017) per edge e = (src → dst):
//   a_e = 1 / sqrt(d̂_dst d̂_src), d̂ = degree + 1 (the self-loop's share),
// the destination's degree its in-edges, the source's its out-edges (equal in a symmetric graph).
template <class T>
struct GcnWeightOp {
  const std::uint32_t* offsets;    // num_dst + 1
  const std::uint32_t* t_offsets;  // num_src + 1
  const std::uint32_t* src;
  const std::uint32_t* dst;
  T* a;
  FGN_HD void operator()(std::size_t e) const {
    const std::uint32_t i = dst[e], j = src[e];
    const T di = static_cast<T>(offsets[i + 1] - offsets[i] + 1);
    const T dj = static_cast<T>(t_offsets[j + 1] - t_offsets[j] + 1);
    a[e] = T(1) / std::sqrt(di * dj);
  }
};

// Per destination row i: a_e = w_e / Σ_{e' into i} w_e' for its in-edges (0 where the sum is 0), the
// weights of a weighted mean over the row's edges, summed in edge order.
template <class T>
struct NormaliseWeightsOp {
  const std::uint32_t* offsets;  // num_dst + 1
  const T* w;
  T* a;
  FGN_HD void operator()(std::size_t i) const {
    const std::uint32_t begin = offsets[i], end = offsets[i + 1];
    T s = 0;
    for (std::uint32_t e = begin; e < end; ++e) s += w[e];
    for (std::uint32_t e = begin; e < end; ++e) a[e] = s != T(0) ? w[e] / s : T(0);
  }
};

}  // namespace fgn::detail::nn_weights
