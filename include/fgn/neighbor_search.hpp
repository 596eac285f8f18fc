// Fixed-radius neighbour search on a uniform grid (cell size = search radius), both backends.
//
// A CellGrid bins one point set: cell keys, a stable sort by key (a counting sort on both backends,
// or CUB's radix sort on the GPU — the same permutation), and the first point of every cell. Static sets
// (walls) are binned once and reused; moving sets are binned again each step. find_neighbors then
// builds an exact compressed-sparse-row list, on the GPU in one walk with a single-pass scan of the
// row lengths (or count → scan → fill), on the CPU in one walk (blocks of queries appended in
// order): no cap per particle, nothing truncated. Rows follow the query order, entries are global
// particle indices.
#pragma once

#include <cstddef>
#include <cstdint>
#include <initializer_list>
#include <vector>

#include "fgn/buffer.hpp"
#include "fgn/context.hpp"
#include "fgn/detail/grid.hpp"
#include "fgn/span.hpp"
#include "fgn/vec3.hpp"

namespace fgn {

// A grid over the box [lo, hi] answering queries up to `radius`. When the box would need more than
// max_cells cells (a sparse or runaway point set), cells are enlarged: the search stays exact and
// memory stays bounded. Points outside the box are still found (see detail/grid.hpp).
GridSpec make_grid(Vec3 lo, Vec3 hi, float radius, std::size_t max_cells = std::size_t{1} << 25);

// One binned point set.
class CellGrid {
 public:
  explicit CellGrid(MemorySpace space = MemorySpace::host);
  CellGrid(MemorySpace space, const GridSpec& spec);
  CellGrid(CellGrid&&) noexcept = default;
  CellGrid& operator=(CellGrid&&) noexcept = default;

  void set_spec(const GridSpec& spec);
  const GridSpec& spec() const { return spec_; }

  // Bins the points; point i gets the global index index_offset + i. Enqueues on ctx's stream.
  void bin_async(Context& ctx, Span<const Vec3> points, std::uint32_t index_offset);

  std::size_t size() const { return count_; }
  std::uint32_t index_offset() const { return index_offset_; }
  bool is_binned() const { return binned_; }
  // Local indices (0 .. size) of the points in cell order: a permutation that groups each cell's points.
  Span<const std::uint32_t> sorted_order() const { return {order_sorted_.data(), count_}; }
  Span<const std::uint32_t> cell_begin() const { return cell_begin_.view(); }
  detail::GridView view() const;
  std::size_t memory_bytes() const;

  // How the GPU sorts the points by cell (the same order either way): by counting (the default:
  // atomic counts per cell, their scan, then each point placed by its rank among its cell's members,
  // a cost that grows with the square of a cell's occupancy, tens of points at most in a fluid), or
  // by CUB's radix sort. The CPU always counts.
  enum class GpuSort { counting, radix };
  void set_gpu_sort(GpuSort sort) { gpu_sort_ = sort; }

 private:
  GridSpec spec_;
  GpuSort gpu_sort_ = GpuSort::counting;
  MemorySpace space_;
  std::size_t count_ = 0;
  std::uint32_t index_offset_ = 0;
  bool binned_ = false;
  Buffer<std::uint32_t> keys_, keys_sorted_, order_, order_sorted_, cell_begin_;
  Buffer<Float4> points_sorted_;
};

// Query points; query i is the particle with global index index_offset + i (so it is not listed as its
// own neighbour), or no particle at all when index_offset is no_index.
struct QueryPoints {
  Span<const Vec3> points;
  std::uint32_t index_offset = no_index;
};

class NeighborList;
void find_neighbors_async(Context& ctx, QueryPoints queries, float radius,
                          std::initializer_list<const CellGrid*> grids, NeighborList& out);
bool resolve(Context& ctx, NeighborList& list);

// Neighbour lists in compressed sparse rows: the neighbours of query i are
// indices[offsets[i] .. offsets[i+1]).
class NeighborList {
 public:
  explicit NeighborList(MemorySpace space = MemorySpace::host);

  std::size_t num_rows() const { return rows_; }
  // Entries of the last search (known on the host once it is resolved).
  std::size_t num_entries() const { return entries_; }
  // Entries the list holds without growing.
  std::size_t capacity() const { return indices_.capacity(); }
  float radius() const { return radius_; }
  Span<const std::uint32_t> offsets() const { return {offsets_.data(), rows_ + 1}; }
  Span<const std::uint32_t> indices() const { return {indices_.data(), entries_}; }
  std::size_t memory_bytes() const {
    return (offsets_.capacity() + indices_.capacity() + counts_.capacity()) * 4 + scratch_.capacity() * 8;
  }
  // Copies the rows to the host (for tests and tools).
  std::vector<std::vector<std::uint32_t>> rows_to_host() const;
  // How the GPU builds the list (the same list either way): in one pass (the default: one walk of
  // the candidates, offsets by a single-pass scan) or in three (count, scan, fill: three walks).
  // Query sets of detail::thread_walk_min_queries and more are built in three passes either way.
  // Not while a build is pending: its refill in resolve() needs the scratch of the build it began with.
  void set_single_pass(bool on);
  bool single_pass() const { return single_pass_; }
  // How the GPU walks the query set (the same list either way): by its size (the default: a warp per
  // query below detail::thread_walk_min_queries, a thread per query from it on), or always a warp, or
  // always a thread per query (then in three passes whatever set_single_pass asks). Not while a build
  // is pending.
  enum class GpuWalk { by_size, warp, thread };
  void set_gpu_walk(GpuWalk walk);
  GpuWalk gpu_walk() const { return gpu_walk_; }

 private:
  friend void find_neighbors_async(Context&, QueryPoints, float, std::initializer_list<const CellGrid*>,
                                   NeighborList&);
  friend bool resolve(Context&, NeighborList&);
  void enqueue_cuda_build(Context& ctx, bool refill);
  Buffer<std::uint32_t> counts_, offsets_, indices_;
  // On the GPU: [0] the list's total; in one pass also the scan's tile counter and tile states.
  Buffer<unsigned long long> scratch_;
  bool single_pass_ = true;
  GpuWalk gpu_walk_ = GpuWalk::by_size;
  // The walk and the build of the present query set, from the two choices above and its size.
  bool thread_walk() const;
  bool in_one_pass() const { return single_pass_ && !thread_walk(); }
  std::size_t rows_ = 0, entries_ = 0;
  float radius_ = 0.f;
  // The last search, for a refill after growing.
  detail::GridSetView grids_;
  const Vec3* queries_ = nullptr;
  std::uint32_t query_offset_ = no_index;
  bool pending_ = false;
};

// Every point j of the grids with distance2(x_i, x_j) < radius² (strict) and j != i, for each query
// i; within a row, grid by grid in the order given, each in cell order. Every grid must support the
// radius. Returns with the list complete and its size known (one synchronisation on the GPU).
void find_neighbors(Context& ctx, QueryPoints queries, float radius, std::initializer_list<const CellGrid*> grids,
                    NeighborList& out);

// The same search, only enqueued (no synchronisation: it can be captured in a CUDA graph): counts,
// offsets and the entries that fit the list's present capacity are written.
void find_neighbors_async(Context& ctx, QueryPoints queries, float radius,
                          std::initializer_list<const CellGrid*> grids, NeighborList& out);
// Completes a search of find_neighbors_async: synchronises to learn its size, and when the entries did
// not fit, grows the list and fills it again from the same grids and queries (which must not have
// changed). Returns false in that case, to tell the caller that work enqueued between the search and
// this call saw an incomplete list.
bool resolve(Context& ctx, NeighborList& list);

}  // namespace fgn
