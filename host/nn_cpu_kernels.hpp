// The inner loops of the CPU graph-network operations (host/nn_ops.cpp), written with vectors of
// several lanes and compiled for the instruction sets x86-64 CPUs commonly have (SSE2, AVX2,
// AVX-512), the widest one the CPU supports chosen at run time (cpu_isa.hpp).
//
// Every lane does what the scalar loop does, in the same order: products and sums rounded one by
// one (no fused multiply-add; the build has -ffp-contract=off), sums over the input width in
// increasing index from 0, the bias added last. So the results do not depend on the instruction set,
// the number of threads or the tiling, to the last bit, in float and in double.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

namespace fgn::nn::cpu {

// Weights of a dense layer laid out for the kernels: input k's weights for every output in one
// row, p[k * stride + o], zero beyond the last output (stride: the outputs rounded up to a whole
// number of the widest vectors).
template <class T>
struct PackedWeights {
  std::vector<T> p;
  std::uint32_t inputs = 0, outputs = 0, stride = 0;
  // The weight of input k for output o is m[k * input_step + o * output_step].
  void pack(const T* m, std::size_t input_step, std::size_t output_step, std::uint32_t num_inputs,
            std::uint32_t num_outputs);
};

// One dense layer on rows of the concatenated input [a | b] (b may have no columns):
//   y[r][o] = act(Σ_{k<ca} a[r][k] w[k][o] + Σ_{k<cb} b[r][k] w[ca+k][o] + bias[o]) (+ residual[r][o]),
// act = max(·, 0) when relu, else none; bias and residual may be null. Each of a, b, y and
// residual is row-major with its own row stride.
template <class T>
struct DenseArgs {
  const T* a = nullptr;
  std::size_t lda = 0;
  std::uint32_t ca = 0;
  const T* b = nullptr;
  std::size_t ldb = 0;
  std::uint32_t cb = 0;
  const PackedWeights<T>* w = nullptr;  // ca + cb inputs
  const T* bias = nullptr;
  bool relu = false;
  const T* residual = nullptr;
  std::size_t ldr = 0;
  T* y = nullptr;
  std::size_t ldy = 0;
};
// Rows [r0, r1).
template <class T>
void dense_rows(const DenseArgs<T>& args, std::int64_t r0, std::int64_t r1);

// Kernel-weighted mean over the in-edges of rows [r0, r1) (nn::weighted_mean_forward):
//   wsum[i] = Σ_e w[e];  m[i] = (Σ_e w[e] x[src[e]]) / wsum[i], or 0 when wsum[i] = 0;
// edges e in [offsets[i], offsets[i+1]) in increasing order; m (c columns, row stride ldm) or wsum may be null.
template <class T>
void weighted_mean_rows(const std::uint32_t* offsets, const std::uint32_t* src, const T* w, const T* x, std::uint32_t c,
                        T* m, std::size_t ldm, T* wsum, std::int64_t r0, std::int64_t r1);

// y[i] = Σ_{e ∈ [offsets[i], offsets[i+1])} x[e] over rows [r0, r1) (nn::segment_sum_forward), c columns.
template <class T>
void segment_sum_rows(const std::uint32_t* offsets, const T* x, std::uint32_t c, T* y, std::int64_t r0,
                      std::int64_t r1);

}  // namespace fgn::nn::cpu
