// CUDA neighbour search: cell keys → CUB stable radix sort → first point of each cell (binary search)
// → sorted 16-byte points; lists by count → scan → fill with detail::for_each_neighbor, the same walk
// the CPU twin (host/neighbor_search_cpu.cpp) runs.
#include <cub/block/block_reduce.cuh>

#include <algorithm>

#include "cuda_check.cuh"
#include "device_primitives.cuh"
#include "fgn/detail/neighbor_search_impl.hpp"

namespace fgn::detail::cuda {

namespace {

constexpr unsigned block_threads = 256;

__global__ void cell_keys_kernel(GridSpec spec, const Vec3* __restrict__ points, std::uint32_t n,
                                 std::uint32_t* __restrict__ keys, std::uint32_t* __restrict__ order) {
  const std::uint32_t i = blockIdx.x * blockDim.x + threadIdx.x;
  if (i >= n) return;
  keys[i] = cell_index(spec, cell_of(spec, points[i]));
  order[i] = i;
}

// After the sort, in one launch over max(n, num_cells + 1) threads: thread t gathers the t-th point
// in cell order into the 16-byte array, and sets cell_begin[t] = the first sorted position whose key
// is >= t (a binary search).
__global__ void finish_bin_kernel(const Vec3* __restrict__ points, const std::uint32_t* __restrict__ keys_sorted,
                                  const std::uint32_t* __restrict__ order_sorted, std::uint32_t n,
                                  std::uint32_t num_cells, std::uint32_t index_offset,
                                  std::uint32_t* __restrict__ cell_begin, Float4* __restrict__ out) {
  const std::uint32_t t = blockIdx.x * blockDim.x + threadIdx.x;
  if (t < n) {
    const std::uint32_t i = order_sorted[t];
    const Vec3 p = points[i];
    reinterpret_cast<float4*>(out)[t] = make_float4(p.x, p.y, p.z, __uint_as_float(index_offset + i));
  }
  if (t <= num_cells) {
    std::uint32_t lo = 0, hi = n;
    while (lo < hi) {
      const std::uint32_t mid = lo + (hi - lo) / 2;
      if (keys_sorted[mid] < t) {
        lo = mid + 1;
      } else {
        hi = mid;
      }
    }
    cell_begin[t] = lo;
  }
}

__global__ void __launch_bounds__(block_threads)
    count_neighbors_kernel(GridSetView set, const Vec3* __restrict__ q, std::uint32_t nq, std::uint32_t q_offset,
                           float r2, std::uint32_t* __restrict__ counts, unsigned long long* __restrict__ total) {
  const std::uint32_t i = blockIdx.x * blockDim.x + threadIdx.x;
  std::uint32_t c = 0;
  if (i < nq) {
    const std::uint32_t self = q_offset == no_index ? no_index : q_offset + i;
    for_each_neighbor(set, q[i], self, r2, [&](std::uint32_t, const Float4&) { ++c; });
    counts[i] = c;
  } else if (i == nq) {
    counts[i] = 0;  // the scan's extra element: offsets[nq] becomes the total
  }
  using Reduce = cub::BlockReduce<unsigned long long, block_threads>;
  __shared__ typename Reduce::TempStorage temp;
  const unsigned long long block_total = Reduce(temp).Sum(static_cast<unsigned long long>(c));
  if (threadIdx.x == 0 && block_total > 0) atomicAdd(total, block_total);
}

__global__ void __launch_bounds__(block_threads)
    fill_neighbors_kernel(GridSetView set, const Vec3* __restrict__ q, std::uint32_t nq, std::uint32_t q_offset,
                          float r2, const std::uint32_t* __restrict__ offsets, std::uint32_t* __restrict__ indices,
                          const unsigned long long* __restrict__ total, unsigned long long capacity) {
  const std::uint32_t i = blockIdx.x * blockDim.x + threadIdx.x;
  if (i >= nq || *total > capacity) return;  // too small: resolve() grows the list and fills it again
  const std::uint32_t self = q_offset == no_index ? no_index : q_offset + i;
  std::uint32_t w = offsets[i];
  for_each_neighbor(set, q[i], self, r2, [&](std::uint32_t j, const Float4&) { indices[w++] = j; });
}

}  // namespace

void bin_points(Context& ctx, const GridSpec& spec, const Vec3* points, std::uint32_t n, std::uint32_t index_offset,
                BinArrays a) {
  cudaStream_t s = to_stream(ctx.stream());
  const auto cells = static_cast<std::uint32_t>(spec.num_cells());
  if (n > 0) {
    cell_keys_kernel<<<grid_size(n, block_threads), block_threads, 0, s>>>(spec, points, n, a.keys, a.order);
    FGN_CUDA_CHECK_LAUNCH(s);
    sort_pairs_async(ctx, a.keys, a.keys_sorted, a.order, a.order_sorted, n, bits_for(cells));
  }
  const std::size_t threads = std::max<std::size_t>(n, std::size_t{cells} + 1);
  finish_bin_kernel<<<grid_size(threads, block_threads), block_threads, 0, s>>>(
      points, a.keys_sorted, a.order_sorted, n, cells, index_offset, a.cell_begin, a.points_sorted);
  FGN_CUDA_CHECK_LAUNCH(s);
}

void count_and_scan_neighbors(Context& ctx, const GridSetView& grids, const Vec3* q, std::uint32_t nq,
                              std::uint32_t q_offset, float r2, std::uint32_t* counts, std::uint32_t* offsets,
                              unsigned long long* total) {
  cudaStream_t s = to_stream(ctx.stream());
  FGN_CUDA_CHECK(cudaMemsetAsync(total, 0, sizeof(unsigned long long), s));
  count_neighbors_kernel<<<grid_size(std::size_t{nq} + 1, block_threads), block_threads, 0, s>>>(grids, q, nq, q_offset,
                                                                                                  r2, counts, total);
  FGN_CUDA_CHECK_LAUNCH(s);
  exclusive_sum_async(ctx, counts, offsets, std::size_t{nq} + 1);
}

void fill_neighbors(Context& ctx, const GridSetView& grids, const Vec3* q, std::uint32_t nq, std::uint32_t q_offset,
                    float r2, const std::uint32_t* offsets, std::uint32_t* indices, const unsigned long long* total,
                    std::size_t capacity) {
  if (nq == 0) return;
  cudaStream_t s = to_stream(ctx.stream());
  fill_neighbors_kernel<<<grid_size(nq, block_threads), block_threads, 0, s>>>(grids, q, nq, q_offset, r2, offsets,
                                                                               indices, total, capacity);
  FGN_CUDA_CHECK_LAUNCH(s);
}

}  // namespace fgn::detail::cuda
