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

// A warp per query, a lane per stencil cell (27 of 32 lanes; see for_each_neighbor_in_stencil_cell):
// the chain of dependent loads per thread is one cell long instead of 27, which is what bounds the
// search's latency on small sets. Counts are summed over the warp; the fill gives each lane its
// offset by an exclusive scan over the lanes, so the entries land in for_each_neighbor's order.
constexpr unsigned warps_per_block = block_threads / 32;

__device__ __forceinline__ std::uint32_t lane_count(const GridSetView& set, Vec3 q, std::uint32_t self, float r2,
                                                    unsigned lane) {
  std::uint32_t c = 0;
  if (lane < 27)
    for (int s = 0; s < set.count; ++s)
      for_each_neighbor_in_stencil_cell(set.grids[s], cell_of(set.grids[s].spec, q), static_cast<int>(lane), q, self,
                                        r2, [&](std::uint32_t, const Float4&) { ++c; });
  return c;
}

__global__ void __launch_bounds__(block_threads)
    count_neighbors_kernel(GridSetView set, const Vec3* __restrict__ q, std::uint32_t nq, std::uint32_t q_offset,
                           float r2, std::uint32_t* __restrict__ counts, unsigned long long* __restrict__ total) {
  const unsigned lane = threadIdx.x & 31u;
  const std::uint32_t i = blockIdx.x * warps_per_block + (threadIdx.x >> 5);
  std::uint32_t c = 0;
  if (i < nq) {
    const std::uint32_t self = q_offset == no_index ? no_index : q_offset + i;
    c = lane_count(set, q[i], self, r2, lane);
#pragma unroll
    for (int off = 16; off > 0; off >>= 1) c += __shfl_xor_sync(0xffffffffu, c, off);
    if (lane == 0) counts[i] = c;
  } else if (i == nq && lane == 0) {
    counts[i] = 0;  // the scan's extra element: offsets[nq] becomes the total
  }
  using Reduce = cub::BlockReduce<unsigned long long, block_threads>;
  __shared__ typename Reduce::TempStorage temp;
  const unsigned long long block_total = Reduce(temp).Sum(lane == 0 ? static_cast<unsigned long long>(c) : 0ull);
  if (threadIdx.x == 0 && block_total > 0) atomicAdd(total, block_total);
}

__global__ void __launch_bounds__(block_threads)
    fill_neighbors_kernel(GridSetView set, const Vec3* __restrict__ q, std::uint32_t nq, std::uint32_t q_offset,
                          float r2, const std::uint32_t* __restrict__ offsets, std::uint32_t* __restrict__ indices,
                          const unsigned long long* __restrict__ total, unsigned long long capacity) {
  const unsigned lane = threadIdx.x & 31u;
  const std::uint32_t i = blockIdx.x * warps_per_block + (threadIdx.x >> 5);
  if (i >= nq || *total > capacity) return;  // too small: resolve() grows the list and fills it again
  const std::uint32_t self = q_offset == no_index ? no_index : q_offset + i;
  const Vec3 qi = q[i];
  std::uint32_t w = offsets[i];
  // Grid by grid: each lane's cell count, an exclusive scan over the lanes, then the writes.
  for (int s = 0; s < set.count; ++s) {
    const GridView& g = set.grids[s];
    const Int3 c = cell_of(g.spec, qi);
    std::uint32_t n = 0;
    if (lane < 27)
      for_each_neighbor_in_stencil_cell(g, c, static_cast<int>(lane), qi, self, r2,
                                        [&](std::uint32_t, const Float4&) { ++n; });
    std::uint32_t before = n;
#pragma unroll
    for (int off = 1; off < 32; off <<= 1) {
      const std::uint32_t v = __shfl_up_sync(0xffffffffu, before, off);
      if (lane >= static_cast<unsigned>(off)) before += v;
    }
    const std::uint32_t all = __shfl_sync(0xffffffffu, before, 31);
    std::uint32_t at = w + before - n;
    if (lane < 27)
      for_each_neighbor_in_stencil_cell(g, c, static_cast<int>(lane), qi, self, r2,
                                        [&](std::uint32_t j, const Float4&) { indices[at++] = j; });
    w += all;
  }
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
  count_neighbors_kernel<<<grid_size(std::size_t{nq} + 1, warps_per_block), block_threads, 0, s>>>(
      grids, q, nq, q_offset, r2, counts, total);
  FGN_CUDA_CHECK_LAUNCH(s);
  exclusive_sum_async(ctx, counts, offsets, std::size_t{nq} + 1);
}

void fill_neighbors(Context& ctx, const GridSetView& grids, const Vec3* q, std::uint32_t nq, std::uint32_t q_offset,
                    float r2, const std::uint32_t* offsets, std::uint32_t* indices, const unsigned long long* total,
                    std::size_t capacity) {
  if (nq == 0) return;
  cudaStream_t s = to_stream(ctx.stream());
  fill_neighbors_kernel<<<grid_size(nq, warps_per_block), block_threads, 0, s>>>(grids, q, nq, q_offset, r2, offsets,
                                                                                 indices, total, capacity);
  FGN_CUDA_CHECK_LAUNCH(s);
}

}  // namespace fgn::detail::cuda
