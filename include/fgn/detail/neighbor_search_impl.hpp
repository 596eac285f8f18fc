// Backend entry points of the neighbour search (host/neighbor_search_cpu.cpp, cuda/neighbor_search_cuda.cu).
#pragma once

#include <cstddef>
#include <cstdint>

#include "fgn/buffer.hpp"
#include "fgn/context.hpp"
#include "fgn/detail/grid.hpp"
#include "fgn/vec3.hpp"

namespace fgn::detail {

struct BinArrays {
  std::uint32_t* keys;          // n (scratch of the bin, as are keys_sorted and order)
  std::uint32_t* keys_sorted;   // n
  std::uint32_t* order;         // n
  std::uint32_t* order_sorted;  // n: local index of the k-th point in cell order
  std::uint32_t* cell_begin;    // num_cells + 1
  Float4* points_sorted;        // n
};

namespace cpu {
void bin_points(const GridSpec& spec, const Vec3* points, std::uint32_t n, std::uint32_t index_offset, BinArrays a);
// counts, offsets (nq + 1) and the entries in one walk per query; `indices` is resized to the
// entries (growing as needed). Returns their number; offsets saturate at 2^32 − 1 beyond that.
std::size_t build_neighbors(const GridSetView& grids, const Vec3* q, std::uint32_t nq, std::uint32_t q_offset, float r2,
                            std::uint32_t* counts, std::uint32_t* offsets, Buffer<std::uint32_t>& indices);
}  // namespace cpu

// The GPU's one-pass list build works on tiles of this many queries; it needs 2 words of scratch
// and one per tile.
inline constexpr std::uint32_t neighbor_tile_queries = 8;
inline std::size_t neighbor_scratch_words(std::uint32_t nq) {
  return 2 + (std::size_t{nq} + neighbor_tile_queries - 1) / neighbor_tile_queries;
}

// The GPU walks a query set a warp per query (a lane per stencil cell: the short dependent-load
// chains suit small, latency-bound sets) below this many queries, and a thread per query from it on
// (enough queries to fill the card; the cell-ordered queries read coalesced). The one-pass build is
// a warp walk, so from this size on the list is built in three passes whatever
// NeighborList::set_single_pass asks. (NeighborList::set_gpu_walk can fix either walk.)
inline constexpr std::uint32_t thread_walk_min_queries = 1u << 18;
inline bool gpu_thread_walk(std::uint32_t nq) { return nq >= thread_walk_min_queries; }

namespace cuda {
// counting: sorted by counting (CellGrid::GpuSort::counting), else by CUB's radix sort.
void bin_points(Context& ctx, const GridSpec& spec, const Vec3* points, std::uint32_t n, std::uint32_t index_offset,
                BinArrays a, bool counting);
// The list in one pass: offsets (nq + 1 entries), the list's total (scratch[0], device memory;
// scratch holds neighbor_scratch_words(nq)) and the rows that fit `capacity`. Enqueued only.
void build_neighbors(Context& ctx, const GridSetView& grids, const Vec3* q, std::uint32_t nq, std::uint32_t q_offset,
                     float r2, std::uint32_t* offsets, std::uint32_t* indices, unsigned long long* scratch,
                     std::size_t capacity);
// The same in three passes, a thread per query (thread_walk) or a warp:
// Writes counts and their sum (into *total, device memory), and the exclusive scan of counts into
// offsets (nq + 1 entries). Enqueued only.
void count_and_scan_neighbors(Context& ctx, const GridSetView& grids, const Vec3* q, std::uint32_t nq,
                              std::uint32_t q_offset, float r2, std::uint32_t* counts, std::uint32_t* offsets,
                              unsigned long long* total, bool thread_walk);
// Fills the list when its total (device) fits `capacity`; does nothing otherwise.
void fill_neighbors(Context& ctx, const GridSetView& grids, const Vec3* q, std::uint32_t nq, std::uint32_t q_offset,
                    float r2, const std::uint32_t* offsets, std::uint32_t* indices, const unsigned long long* total,
                    std::size_t capacity, bool thread_walk);
}  // namespace cuda

}  // namespace fgn::detail
