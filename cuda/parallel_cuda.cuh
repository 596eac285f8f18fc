// CUDA side of detail::parallel_for: one templated kernel, instantiated per operation type.
#pragma once

#include <cub/block/block_reduce.cuh>

#include "cuda_check.cuh"
#include "fgn/detail/parallel.hpp"

namespace fgn::detail::cuda {

template <class Op>
__global__ void __launch_bounds__(256) for_each_kernel(Op op, std::uint32_t n) {
  const std::uint32_t i = blockIdx.x * blockDim.x + threadIdx.x;
  if (i < n) op(i);
}

template <class Op>
void launch_for_each(Context& ctx, std::uint32_t n, const Op& op) {
  constexpr unsigned threads = 256;
  cudaStream_t s = to_stream(ctx.stream());
  for_each_kernel<<<grid_size(n, threads), threads, 0, s>>>(op, n);
  FGN_CUDA_CHECK_LAUNCH(s);
}

struct MaxOp {
  __device__ __forceinline__ float operator()(float a, float b) const { return a > b ? a : b; }
};

// Non-negative floats compare like their bit patterns as signed integers, so atomicMax on the bits
// takes the maximum (+inf included; NaN never reaches here: operations map it to +inf).
template <class Op>
__global__ void __launch_bounds__(256) max_kernel(Op op, std::uint32_t n, float* out) {
  using Reduce = cub::BlockReduce<float, 256>;
  __shared__ typename Reduce::TempStorage temp;
  const std::uint32_t i = blockIdx.x * blockDim.x + threadIdx.x;
  const float v = i < n ? op(i) : 0.f;
  const float m = Reduce(temp).Reduce(v, MaxOp{});
  if (threadIdx.x == 0) atomicMax(reinterpret_cast<int*>(out), __float_as_int(m));
}

template <class Op>
void launch_max(Context& ctx, std::uint32_t n, const Op& op, float* out) {
  cudaStream_t s = to_stream(ctx.stream());
  FGN_CUDA_CHECK(cudaMemsetAsync(out, 0, sizeof(float), s));
  if (n == 0) return;
  max_kernel<<<grid_size(n, 256), 256, 0, s>>>(op, n, out);
  FGN_CUDA_CHECK_LAUNCH(s);
}

template <class Op>
__global__ void __launch_bounds__(256) count_kernel(Op op, std::uint32_t n, std::uint32_t* out) {
  using Reduce = cub::BlockReduce<std::uint32_t, 256>;
  __shared__ typename Reduce::TempStorage temp;
  const std::uint32_t i = blockIdx.x * blockDim.x + threadIdx.x;
  const std::uint32_t v = i < n ? static_cast<std::uint32_t>(op(i)) : 0u;
  const std::uint32_t c = Reduce(temp).Sum(v);
  if (threadIdx.x == 0 && c > 0) atomicAdd(out, c);
}

template <class Op>
void launch_count(Context& ctx, std::uint32_t n, const Op& op, std::uint32_t* out) {
  cudaStream_t s = to_stream(ctx.stream());
  FGN_CUDA_CHECK(cudaMemsetAsync(out, 0, sizeof(std::uint32_t), s));
  if (n == 0) return;
  count_kernel<<<grid_size(n, 256), 256, 0, s>>>(op, n, out);
  FGN_CUDA_CHECK_LAUNCH(s);
}

}  // namespace fgn::detail::cuda

// Each DEFINE follows the matching DECLARE (include the header that declares the operation's launcher).
#define FGN_DEFINE_CUDA_MAX(Op)                                                                              \
  FGN_DECLARE_CUDA_MAX(Op)                                                                                   \
  void fgn::detail::cuda::Max<Op>::run(Context& ctx, std::uint32_t n, const Op& op, float* out) {            \
    launch_max(ctx, n, op, out);                                                                             \
  }
#define FGN_DEFINE_CUDA_COUNT(Op)                                                                            \
  FGN_DECLARE_CUDA_COUNT(Op)                                                                                 \
  void fgn::detail::cuda::Count<Op>::run(Context& ctx, std::uint32_t n, const Op& op, std::uint32_t* out) {  \
    launch_count(ctx, n, op, out);                                                                           \
  }

#define FGN_DEFINE_CUDA_FOR_EACH(Op)                                                         \
  FGN_DECLARE_CUDA_FOR_EACH(Op)                                                              \
  void fgn::detail::cuda::ForEach<Op>::run(Context& ctx, std::uint32_t n, const Op& op) {    \
    launch_for_each(ctx, n, op);                                                             \
  }
