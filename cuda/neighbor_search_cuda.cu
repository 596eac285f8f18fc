// CUDA neighbour search: the points sorted by cell, by counting (atomic counts per cell, a scan that
// gives the cells' starts, each point placed by its rank within its cell) or by CUB's stable radix
// sort of cell keys (then the cells' starts by binary search), into sorted 16-byte points. Lists in
// one pass (build_neighbors_kernel: one walk, row offsets by a single-pass scan with decoupled
// look-back, entries from the walk's hit masks), or in three (count → CUB scan → fill, which walks
// again; a warp per query, or a thread per query for large sets), all in the order of
// detail::for_each_neighbor, the walk the CPU twin (host/neighbor_search_cpu.cpp) runs.
#include <cub/block/block_reduce.cuh>
#include <cuda/atomic>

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

// ---- Binning by counting (the default) ----------------------------------------------------------
// Each point takes a rank in its cell's arrival order (an atomic count per cell); the exclusive scan
// of the counts gives the cells' starts; the cells' members are scattered in that arrival order and
// then each moved to its rank by local index among its cell's members, so the result is the stable
// sort's: by cell, and by index within a cell. A few short kernels, where the radix sort's passes
// run on a handful of blocks at small sizes; measured up to 10M points, it is the faster at every
// size. Scratch: a.keys (each point's cell), a.order (its arrival rank), a.keys_sorted (the cells'
// members in arrival order); the counts are made in a.cell_begin.

__global__ void count_cells_kernel(GridSpec spec, const Vec3* __restrict__ points, std::uint32_t n,
                                   std::uint32_t* __restrict__ keys, std::uint32_t* __restrict__ rank,
                                   std::uint32_t* __restrict__ counts) {
  const std::uint32_t i = blockIdx.x * blockDim.x + threadIdx.x;
  if (i >= n) return;
  const std::uint32_t key = cell_index(spec, cell_of(spec, points[i]));
  keys[i] = key;
  rank[i] = atomicAdd(counts + key, 1u);
}

__global__ void scatter_cells_kernel(const std::uint32_t* __restrict__ keys, const std::uint32_t* __restrict__ rank,
                                     const std::uint32_t* __restrict__ cell_begin, std::uint32_t n,
                                     std::uint32_t* __restrict__ members) {
  const std::uint32_t i = blockIdx.x * blockDim.x + threadIdx.x;
  if (i < n) members[cell_begin[keys[i]] + rank[i]] = i;
}

__global__ void order_cells_kernel(const Vec3* __restrict__ points, const std::uint32_t* __restrict__ keys,
                                   const std::uint32_t* __restrict__ cell_begin,
                                   const std::uint32_t* __restrict__ members, std::uint32_t n,
                                   std::uint32_t index_offset, std::uint32_t* __restrict__ order_sorted,
                                   Float4* __restrict__ out) {
  const std::uint32_t i = blockIdx.x * blockDim.x + threadIdx.x;
  if (i >= n) return;
  const std::uint32_t key = keys[i], begin = cell_begin[key], end = cell_begin[key + 1];
  std::uint32_t at = begin;
  for (std::uint32_t u = begin; u < end; ++u) at += members[u] < i ? 1u : 0u;
  order_sorted[at] = i;
  const Vec3 p = points[i];
  reinterpret_cast<float4*>(out)[at] = make_float4(p.x, p.y, p.z, __uint_as_float(index_offset + i));
}

// Below thread_walk_min_queries both list builds give a query a warp and each stencil cell a lane
// (27 of 32 lanes; see for_each_neighbor_in_stencil_cell): the chain of dependent loads per thread is
// one cell long instead of 27, which is what bounds the search's latency on small sets. A lane's
// entries are placed by an exclusive scan over the lanes, so they land in for_each_neighbor's order.
constexpr unsigned warps_per_block = block_threads / 32;
static_assert(warps_per_block == neighbor_tile_queries, "a tile of the one-pass build is a block");

// The sum over the warp's lanes (in every lane), and the inclusive scan over them.
template <class T>
__device__ __forceinline__ T warp_sum(T v) {
#pragma unroll
  for (int off = 16; off > 0; off >>= 1) v += __shfl_xor_sync(0xffffffffu, v, off);
  return v;
}

template <class T>
__device__ __forceinline__ T warp_inclusive_scan(T v, unsigned lane) {
#pragma unroll
  for (int off = 1; off < 32; off <<= 1) {
    const T u = __shfl_up_sync(0xffffffffu, v, off);
    if (lane >= static_cast<unsigned>(off)) v += u;
  }
  return v;
}

// ---- One pass ----------------------------------------------------------------------------------
// A block (a tile of warps_per_block queries, a warp each) walks its queries' stencil cells once,
// a lane per cell, keeping each cell's hits as a bit mask of its points. The tile's row offsets
// follow from the sum of all earlier tiles, found by decoupled look-back over the tiles' published
// states (tiles are numbered in the order blocks start, so every tile waited on is running or done);
// the entries are then written from the masks without a second walk. Cells of more than 64 points
// (rare: coarse cells of a runaway set) are walked again for their entries.
//
// scratch (neighbor_scratch_words): [0] the list's total, [1] tiles started, [2 + t] tile t's state:
// a flag in the top two bits (0 none yet, aggregate, inclusive prefix) over a sum of row lengths.
constexpr unsigned long long tile_aggregate = 1ull << 62, tile_inclusive = 2ull << 62;
constexpr unsigned long long tile_value = (1ull << 62) - 1, tile_flags = ~tile_value;
constexpr int mask_bits = 64;

// Called by one whole warp: publishes the tile's aggregate, adds up its predecessors' (32 at a time)
// back to the nearest inclusive prefix, publishes its own inclusive prefix and returns the sum of
// every earlier tile.
__device__ unsigned long long tile_exclusive_prefix(unsigned long long* state, std::uint32_t tile,
                                                    unsigned long long aggregate, unsigned lane) {
  using Ref = ::cuda::atomic_ref<unsigned long long, ::cuda::thread_scope_device>;
  if (tile == 0) {
    if (lane == 0) Ref(state[0]).store(tile_inclusive | aggregate, ::cuda::memory_order_relaxed);
    return 0;
  }
  if (lane == 0) Ref(state[tile]).store(tile_aggregate | aggregate, ::cuda::memory_order_relaxed);
  unsigned long long exclusive = 0;
  long long nearest = static_cast<long long>(tile) - 1;  // the nearest predecessor not yet added
  for (;;) {
    const long long j = nearest - static_cast<long long>(lane);
    unsigned long long s = tile_inclusive;  // before tile 0: an inclusive prefix of 0
    if (j >= 0) {
      do {
        s = Ref(state[j]).load(::cuda::memory_order_relaxed);
      } while ((s & tile_flags) == 0);
    }
    const unsigned inclusive = __ballot_sync(0xffffffffu, (s & tile_flags) == tile_inclusive);
    const unsigned last = inclusive ? static_cast<unsigned>(__ffs(static_cast<int>(inclusive)) - 1) : 31u;
    exclusive += warp_sum<unsigned long long>(lane <= last ? (s & tile_value) : 0ull);
    if (inclusive) break;
    nearest -= 32;
  }
  if (lane == 0) Ref(state[tile]).store(tile_inclusive | (exclusive + aggregate), ::cuda::memory_order_relaxed);
  return exclusive;
}

__global__ void __launch_bounds__(block_threads)
    build_neighbors_kernel(GridSetView set, const Vec3* __restrict__ q, std::uint32_t nq, std::uint32_t q_offset,
                           float r2, std::uint32_t* __restrict__ offsets, std::uint32_t* __restrict__ indices,
                           unsigned long long* __restrict__ scratch, unsigned long long capacity) {
  __shared__ std::uint32_t tile_s;
  __shared__ unsigned long long warp_count[warps_per_block], warp_begin[warps_per_block];
  const unsigned lane = threadIdx.x & 31u, warp = threadIdx.x >> 5;
  if (threadIdx.x == 0) tile_s = atomicAdd(reinterpret_cast<unsigned int*>(scratch + 1), 1u);
  __syncthreads();
  const std::uint32_t tile = tile_s;
  const std::uint32_t i = tile * warps_per_block + warp;
  const bool active = i < nq;  // uniform over the warp

  // The walk: lane k < 27 takes stencil cell k of every grid.
  std::uint64_t mask[max_grids_per_query];
  std::uint32_t begin[max_grids_per_query], hits[max_grids_per_query];
  bool walk_again[max_grids_per_query];
  Vec3 qi{0.f, 0.f, 0.f};
  std::uint32_t self = no_index;
  std::uint32_t lane_hits = 0;
  if (active) {
    qi = q[i];
    self = q_offset == no_index ? no_index : q_offset + i;
  }
#pragma unroll
  for (int s = 0; s < max_grids_per_query; ++s) {
    mask[s] = 0;
    begin[s] = 0;
    hits[s] = 0;
    walk_again[s] = false;
    std::uint32_t end = 0;
    if (active && s < set.count && lane < 27 &&
        stencil_cell_range(set.grids[s], cell_of(set.grids[s].spec, qi), static_cast<int>(lane), begin[s], end)) {
      walk_again[s] = end - begin[s] > mask_bits;
      for (std::uint32_t p = begin[s]; p < end; ++p) {
        if (is_neighbor(load_point(set.grids[s].points + p), qi, self, r2)) {
          ++hits[s];
          if (p - begin[s] < mask_bits) mask[s] |= std::uint64_t{1} << (p - begin[s]);
        }
      }
    }
    lane_hits += hits[s];
  }
  const auto row = static_cast<unsigned long long>(warp_sum(lane_hits));
  if (lane == 0) warp_count[warp] = active ? row : 0ull;
  __syncthreads();

  // The tile's offsets: a scan over its warps, then the sum of the earlier tiles.
  if (warp == 0) {
    const unsigned long long mine = lane < warps_per_block ? warp_count[lane] : 0ull;
    const unsigned long long incl = warp_inclusive_scan(mine, lane);
    const unsigned long long aggregate = __shfl_sync(0xffffffffu, incl, 31);
    const unsigned long long before = tile_exclusive_prefix(scratch + 2, tile, aggregate, lane);
    if (lane < warps_per_block) warp_begin[lane] = before + incl - mine;
    if (lane == 0 && nq > 0 && tile == (nq - 1) / warps_per_block) {
      const unsigned long long total = before + aggregate;
      scratch[0] = total;
      offsets[nq] = static_cast<std::uint32_t>(min(total, 0xffffffffull));
    }
  }
  __syncthreads();
  if (!active) return;
  const unsigned long long row_begin = warp_begin[warp];
  if (lane == 0) offsets[i] = static_cast<std::uint32_t>(min(row_begin, 0xffffffffull));
  if (row_begin + row > capacity) return;  // too small: resolve() grows the list and builds it again

  // The entries, grid by grid, lanes in stencil order.
  unsigned long long w = row_begin;
#pragma unroll
  for (int s = 0; s < max_grids_per_query; ++s) {
    if (s >= set.count) break;
    const auto incl = static_cast<unsigned long long>(warp_inclusive_scan(hits[s], lane));
    unsigned long long at = w + incl - hits[s];
    w += __shfl_sync(0xffffffffu, incl, 31);
    if (hits[s] == 0) continue;
    const GridView& g = set.grids[s];
    if (!walk_again[s]) {
      for (std::uint64_t m = mask[s]; m != 0; m &= m - 1)
        indices[at++] = bits_from_float(load_point(g.points + begin[s] + (__ffsll(static_cast<long long>(m)) - 1)).w);
    } else {
      for_each_neighbor_in_stencil_cell(g, cell_of(g.spec, qi), static_cast<int>(lane), qi, self, r2,
                                        [&](std::uint32_t j, const Float4&) { indices[at++] = j; });
    }
  }
}

// ---- Three passes: count, scan (CUB), fill (which walks again) ----------------------------------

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
    c = warp_sum(lane_count(set, q[i], self, r2, lane));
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
    const std::uint32_t before = warp_inclusive_scan(n, lane);
    const std::uint32_t all = __shfl_sync(0xffffffffu, before, 31);
    std::uint32_t at = w + before - n;
    if (lane < 27)
      for_each_neighbor_in_stencil_cell(g, c, static_cast<int>(lane), qi, self, r2,
                                        [&](std::uint32_t j, const Float4&) { indices[at++] = j; });
    w += all;
  }
}

// A thread per query (query sets of thread_walk_min_queries and more): the walk of
// detail::for_each_neighbor itself.
__global__ void __launch_bounds__(block_threads)
    count_neighbors_thread_kernel(GridSetView set, const Vec3* __restrict__ q, std::uint32_t nq,
                                  std::uint32_t q_offset, float r2, std::uint32_t* __restrict__ counts,
                                  unsigned long long* __restrict__ total) {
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
    fill_neighbors_thread_kernel(GridSetView set, const Vec3* __restrict__ q, std::uint32_t nq,
                                 std::uint32_t q_offset, float r2, const std::uint32_t* __restrict__ offsets,
                                 std::uint32_t* __restrict__ indices, const unsigned long long* __restrict__ total,
                                 unsigned long long capacity) {
  const std::uint32_t i = blockIdx.x * blockDim.x + threadIdx.x;
  if (i >= nq || *total > capacity) return;  // too small: resolve() grows the list and fills it again
  const std::uint32_t self = q_offset == no_index ? no_index : q_offset + i;
  std::uint32_t w = offsets[i];
  for_each_neighbor(set, q[i], self, r2, [&](std::uint32_t j, const Float4&) { indices[w++] = j; });
}

}  // namespace

void bin_points(Context& ctx, const GridSpec& spec, const Vec3* points, std::uint32_t n, std::uint32_t index_offset,
                BinArrays a, bool counting) {
  cudaStream_t s = to_stream(ctx.stream());
  const auto cells = static_cast<std::uint32_t>(spec.num_cells());
  if (counting) {
    FGN_CUDA_CHECK(cudaMemsetAsync(a.cell_begin, 0, (std::size_t{cells} + 1) * sizeof(std::uint32_t), s));
    if (n > 0) {
      count_cells_kernel<<<grid_size(n, block_threads), block_threads, 0, s>>>(spec, points, n, a.keys, a.order,
                                                                              a.cell_begin);
      FGN_CUDA_CHECK_LAUNCH(s);
    }
    exclusive_sum_async(ctx, a.cell_begin, a.cell_begin, std::size_t{cells} + 1);  // in place
    if (n == 0) return;
    scatter_cells_kernel<<<grid_size(n, block_threads), block_threads, 0, s>>>(a.keys, a.order, a.cell_begin, n,
                                                                              a.keys_sorted);
    FGN_CUDA_CHECK_LAUNCH(s);
    order_cells_kernel<<<grid_size(n, block_threads), block_threads, 0, s>>>(
        points, a.keys, a.cell_begin, a.keys_sorted, n, index_offset, a.order_sorted, a.points_sorted);
    FGN_CUDA_CHECK_LAUNCH(s);
    return;
  }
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

void build_neighbors(Context& ctx, const GridSetView& grids, const Vec3* q, std::uint32_t nq, std::uint32_t q_offset,
                     float r2, std::uint32_t* offsets, std::uint32_t* indices, unsigned long long* scratch,
                     std::size_t capacity) {
  cudaStream_t s = to_stream(ctx.stream());
  FGN_CUDA_CHECK(cudaMemsetAsync(scratch, 0, neighbor_scratch_words(nq) * sizeof(unsigned long long), s));
  if (nq == 0) {
    FGN_CUDA_CHECK(cudaMemsetAsync(offsets, 0, sizeof(std::uint32_t), s));
    return;
  }
  const auto tiles = static_cast<unsigned>(neighbor_scratch_words(nq) - 2);
  build_neighbors_kernel<<<tiles, block_threads, 0, s>>>(grids, q, nq, q_offset, r2, offsets, indices, scratch,
                                                         capacity);
  FGN_CUDA_CHECK_LAUNCH(s);
}

void count_and_scan_neighbors(Context& ctx, const GridSetView& grids, const Vec3* q, std::uint32_t nq,
                              std::uint32_t q_offset, float r2, std::uint32_t* counts, std::uint32_t* offsets,
                              unsigned long long* total, bool thread_walk) {
  cudaStream_t s = to_stream(ctx.stream());
  FGN_CUDA_CHECK(cudaMemsetAsync(total, 0, sizeof(unsigned long long), s));
  if (thread_walk) {
    count_neighbors_thread_kernel<<<grid_size(std::size_t{nq} + 1, block_threads), block_threads, 0, s>>>(
        grids, q, nq, q_offset, r2, counts, total);
  } else {
    count_neighbors_kernel<<<grid_size(std::size_t{nq} + 1, warps_per_block), block_threads, 0, s>>>(
        grids, q, nq, q_offset, r2, counts, total);
  }
  FGN_CUDA_CHECK_LAUNCH(s);
  exclusive_sum_async(ctx, counts, offsets, std::size_t{nq} + 1);
}

void fill_neighbors(Context& ctx, const GridSetView& grids, const Vec3* q, std::uint32_t nq, std::uint32_t q_offset,
                    float r2, const std::uint32_t* offsets, std::uint32_t* indices, const unsigned long long* total,
                    std::size_t capacity, bool thread_walk) {
  if (nq == 0) return;
  cudaStream_t s = to_stream(ctx.stream());
  if (thread_walk) {
    fill_neighbors_thread_kernel<<<grid_size(nq, block_threads), block_threads, 0, s>>>(
        grids, q, nq, q_offset, r2, offsets, indices, total, capacity);
  } else {
    fill_neighbors_kernel<<<grid_size(nq, warps_per_block), block_threads, 0, s>>>(grids, q, nq, q_offset, r2,
                                                                                   offsets, indices, total, capacity);
  }
  FGN_CUDA_CHECK_LAUNCH(s);
}

}  // namespace fgn::detail::cuda
