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

// A warp per row; the lanes take consecutive entries.
template <class Op>
__global__ void __launch_bounds__(256) for_entries_kernel(Op op, std::uint32_t rows,
                                                          const std::uint32_t* __restrict__ offsets) {
  const auto r = static_cast<std::uint32_t>((static_cast<std::size_t>(blockIdx.x) * blockDim.x + threadIdx.x) / 32u);
  if (r >= rows) return;
  const std::uint32_t end = offsets[r + 1];
  for (std::uint32_t e = offsets[r] + (threadIdx.x & 31u); e < end; e += 32u) op(r, e);
}

template <class Op>
void launch_for_entries(Context& ctx, std::uint32_t rows, const std::uint32_t* offsets, const Op& op) {
  cudaStream_t s = to_stream(ctx.stream());
  for_entries_kernel<<<grid_size(std::size_t{rows} * 32u, 256), 256, 0, s>>>(op, rows, offsets);
  FGN_CUDA_CHECK_LAUNCH(s);
}

// A warp per row, 32 entries at a time: a ballot of the kept ones places each at its rank.
template <bool Fill, class Op>
__global__ void __launch_bounds__(256) filter_rows_kernel(Op op, std::uint32_t rows,
                                                          const std::uint32_t* __restrict__ offsets,
                                                          std::uint32_t* __restrict__ counts,
                                                          const std::uint32_t* __restrict__ out_offsets) {
  const auto r = static_cast<std::uint32_t>((static_cast<std::size_t>(blockIdx.x) * blockDim.x + threadIdx.x) / 32u);
  if (r >= rows) return;  // the whole warp
  const std::uint32_t o = op.out_row(r);
  if (o == 0xFFFFFFFFu) return;  // no_index: a skipped row (the whole warp)
  const unsigned lane = threadIdx.x & 31u;
  std::uint32_t w = Fill ? out_offsets[o] : 0u;
  const std::uint32_t end = offsets[r + 1];
  for (std::uint32_t base = offsets[r]; base < end; base += 32u) {
    const std::uint32_t e = base + lane;
    float aux = 0.f;
    const bool keep = e < end && op.keep(r, e, aux);
    const unsigned kept = __ballot_sync(0xffffffffu, keep);
    if (Fill && keep) op.emit(r, e, w + static_cast<std::uint32_t>(__popc(kept & ((1u << lane) - 1u))), aux);
    w += static_cast<std::uint32_t>(__popc(kept));
  }
  if (!Fill && lane == 0) counts[o] = w;
}

template <bool Fill, class Op>
void launch_filter_rows(Context& ctx, std::uint32_t rows, const std::uint32_t* offsets, const Op& op,
                        std::uint32_t* counts, const std::uint32_t* out_offsets) {
  cudaStream_t s = to_stream(ctx.stream());
  filter_rows_kernel<Fill><<<grid_size(std::size_t{rows} * 32u, 256), 256, 0, s>>>(op, rows, offsets, counts,
                                                                                    out_offsets);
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

#define FGN_DEFINE_CUDA_FOR_ENTRIES(Op)                                                                     \
  FGN_DECLARE_CUDA_FOR_ENTRIES(Op)                                                                          \
  void fgn::detail::cuda::ForEntries<Op>::run(Context& ctx, std::uint32_t rows, const std::uint32_t* offsets, \
                                              const Op& op) {                                               \
    launch_for_entries(ctx, rows, offsets, op);                                                             \
  }
#define FGN_DEFINE_CUDA_FILTER_ROWS(Op)                                                                     \
  FGN_DECLARE_CUDA_FILTER_ROWS(Op)                                                                          \
  void fgn::detail::cuda::FilterRows<Op>::count(Context& ctx, std::uint32_t rows, const std::uint32_t* offsets, \
                                                const Op& op, std::uint32_t* counts) {                      \
    launch_filter_rows<false>(ctx, rows, offsets, op, counts, nullptr);                                     \
  }                                                                                                         \
  void fgn::detail::cuda::FilterRows<Op>::compact(Context& ctx, std::uint32_t rows,                         \
                                                  const std::uint32_t* offsets, const Op& op,               \
                                                  const std::uint32_t* out_offsets) {                       \
    launch_filter_rows<true>(ctx, rows, offsets, op, nullptr, out_offsets);                                 \
  }
