// Backend-independent part of the neighbour search: grid geometry, buffers, dispatch.
#include "fgn/neighbor_search.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "fgn/detail/neighbor_search_impl.hpp"
#include "fgn/error.hpp"

namespace fgn {

GridSpec make_grid(Vec3 lo, Vec3 hi, float radius, std::size_t max_cells) {
  FGN_EXPECTS(radius > 0.f && std::isfinite(radius), "neighbour search radius must be positive and finite, got ", radius);
  FGN_EXPECTS(std::isfinite(lo.x) && std::isfinite(lo.y) && std::isfinite(lo.z) && std::isfinite(hi.x) &&
                  std::isfinite(hi.y) && std::isfinite(hi.z),
              "neighbour grid box must be finite");
  FGN_EXPECTS(max_cells >= 1, "max_cells must be at least 1");
  const double l[3] = {lo.x, lo.y, lo.z};
  const double h[3] = {std::max(hi.x, lo.x), std::max(hi.y, lo.y), std::max(hi.z, lo.z)};
  double cell = static_cast<double>(radius) * (1.0 + grid_margin);
  const std::size_t limit = std::min<std::size_t>(max_cells, std::size_t{1} << 31);
  GridSpec g;
  for (int attempt = 0;; ++attempt) {
    double cells = 1.0;
    for (int a = 0; a < 3; ++a) cells *= std::floor((h[a] - l[a]) / cell) + 1.0;
    if (cells <= static_cast<double>(limit)) {
      for (int a = 0; a < 3; ++a) g.dims[a] = static_cast<int>(std::floor((h[a] - l[a]) / cell) + 1.0);
      break;
    }
    // Too many cells: enlarge them so the count fits (the search stays exact, only less selective).
    cell *= std::max(1.001, 1.001 * std::cbrt(cells / static_cast<double>(limit)));
    FGN_EXPECTS(attempt < 1000, "could not fit a neighbour grid into ", limit, " cells");
  }
  for (int a = 0; a < 3; ++a) g.origin[a] = l[a];
  g.cell_size = cell;
  g.inv_cell_size = 1.0 / cell;
  return g;
}

CellGrid::CellGrid(MemorySpace space)
    : space_(space), keys_(space), keys_sorted_(space), order_(space), order_sorted_(space), cell_begin_(space),
      points_sorted_(space) {}

CellGrid::CellGrid(MemorySpace space, const GridSpec& spec) : CellGrid(space) { set_spec(spec); }

void CellGrid::set_spec(const GridSpec& spec) {
  FGN_EXPECTS(spec.num_cells() >= 1 && spec.num_cells() <= (std::size_t{1} << 31), "grid has ", spec.num_cells(),
              " cells; between 1 and 2^31 are supported");
  spec_ = spec;
  binned_ = false;
}

void CellGrid::bin_async(Context& ctx, Span<const Vec3> points, std::uint32_t index_offset) {
  FGN_EXPECTS(ctx.space() == space_, "CellGrid and Context are on different backends");
  FGN_EXPECTS(static_cast<std::uint64_t>(index_offset) + points.size() < no_index,
              "particle indices exceed the 32-bit range");
  const auto n = static_cast<std::uint32_t>(points.size());
  count_ = n;
  index_offset_ = index_offset;
  keys_.resize(n);
  keys_sorted_.resize(n);
  order_.resize(n);
  order_sorted_.resize(n);
  points_sorted_.resize(n);
  cell_begin_.resize(spec_.num_cells() + 1);
  const detail::BinArrays arrays{keys_.data(),         keys_sorted_.data(), order_.data(),
                                 order_sorted_.data(), cell_begin_.data(),  points_sorted_.data()};
  if (ctx.is_cuda()) {
    FGN_CUDA_CALL(detail::cuda::bin_points(ctx, spec_, points.data(), n, index_offset, arrays,
                                           gpu_sort_ == GpuSort::counting));
  } else {
    detail::cpu::bin_points(spec_, points.data(), n, index_offset, arrays);
  }
  binned_ = true;
}

detail::GridView CellGrid::view() const {
  return {spec_, cell_begin_.data(), points_sorted_.data(), static_cast<std::uint32_t>(count_)};
}

std::size_t CellGrid::memory_bytes() const {
  return (keys_.capacity() + keys_sorted_.capacity() + order_.capacity() + order_sorted_.capacity() +
          cell_begin_.capacity()) * sizeof(std::uint32_t) +
         points_sorted_.capacity() * sizeof(Float4);
}

NeighborList::NeighborList(MemorySpace space) : counts_(space), offsets_(space), indices_(space), scratch_(space) {}

std::vector<std::vector<std::uint32_t>> NeighborList::rows_to_host() const {
  std::vector<std::uint32_t> off(rows_ + 1, 0), idx(entries_);
  if (rows_ > 0) detail::copy_bytes(off.data(), MemorySpace::host, offsets_.data(), offsets_.space(), (rows_ + 1) * 4);
  if (entries_ > 0) detail::copy_bytes(idx.data(), MemorySpace::host, indices_.data(), indices_.space(), entries_ * 4);
  std::vector<std::vector<std::uint32_t>> rows(rows_);
  for (std::size_t i = 0; i < rows_; ++i) rows[i].assign(idx.begin() + off[i], idx.begin() + off[i + 1]);
  return rows;
}

void NeighborList::set_single_pass(bool on) {
  FGN_EXPECTS(!pending_, "NeighborList::set_single_pass: a search is pending; resolve() it first");
  single_pass_ = on;
}

void NeighborList::set_gpu_walk(GpuWalk walk) {
  FGN_EXPECTS(!pending_, "NeighborList::set_gpu_walk: a search is pending; resolve() it first");
  gpu_walk_ = walk;
}

bool NeighborList::thread_walk() const {
  return gpu_walk_ == GpuWalk::thread ||
         (gpu_walk_ == GpuWalk::by_size && detail::gpu_thread_walk(static_cast<std::uint32_t>(rows_)));
}

// On the GPU: in one pass, or by count → scan → fill (a refill after growing needs only the fill,
// the counts and offsets being those of the first attempt).
void NeighborList::enqueue_cuda_build([[maybe_unused]] Context& ctx, [[maybe_unused]] bool refill) {
  [[maybe_unused]] const auto nq = static_cast<std::uint32_t>(rows_);
  [[maybe_unused]] const float r2 = radius_ * radius_;
  if (in_one_pass()) {
    FGN_CUDA_CALL(detail::cuda::build_neighbors(ctx, grids_, queries_, nq, query_offset_, r2, offsets_.data(),
                                                indices_.data(), scratch_.data(), indices_.capacity()));
    return;
  }
  if (!refill)
    FGN_CUDA_CALL(detail::cuda::count_and_scan_neighbors(ctx, grids_, queries_, nq, query_offset_, r2,
                                                         counts_.data(), offsets_.data(), scratch_.data(),
                                                         thread_walk()));
  FGN_CUDA_CALL(detail::cuda::fill_neighbors(ctx, grids_, queries_, nq, query_offset_, r2, offsets_.data(),
                                             indices_.data(), scratch_.data(), indices_.capacity(), thread_walk()));
}

void find_neighbors_async(Context& ctx, QueryPoints queries, float radius,
                          std::initializer_list<const CellGrid*> grids, NeighborList& out) {
  FGN_EXPECTS(grids.size() >= 1 && grids.size() <= static_cast<std::size_t>(detail::max_grids_per_query),
              "find_neighbors takes 1 to ", detail::max_grids_per_query, " grids, got ", grids.size());
  FGN_EXPECTS(out.offsets_.space() == ctx.space(), "NeighborList and Context are on different backends");
  FGN_EXPECTS(queries.points.size() < no_index, "too many query points");
  detail::GridSetView set;
  for (const CellGrid* g : grids) {
    FGN_EXPECTS(g != nullptr && g->is_binned(), "find_neighbors: a grid has not been binned");
    FGN_EXPECTS(g->spec().supports_radius(radius), "search radius ", radius, " exceeds the grid's cell size ",
                g->spec().cell_size, " (build the grid for the largest radius)");
    set.grids[set.count++] = g->view();
  }
  const auto nq = static_cast<std::uint32_t>(queries.points.size());
  const float r2 = radius * radius;
  out.radius_ = radius;
  out.rows_ = nq;
  out.grids_ = set;
  out.queries_ = queries.points.data();
  out.query_offset_ = queries.index_offset;
  out.offsets_.resize(nq + 1);

  if (ctx.is_cuda()) {
    if (out.in_one_pass()) {
      out.scratch_.resize(detail::neighbor_scratch_words(nq));
    } else {
      out.counts_.resize(nq + 1);
      out.scratch_.resize(1);
    }
    out.enqueue_cuda_build(ctx, false);
    out.pending_ = true;
    return;
  }
  // CPU: the work is done by the time the call returns, so the list is sized exactly.
  out.counts_.resize(nq + 1);
  const std::size_t total = detail::cpu::build_neighbors(set, queries.points.data(), nq, queries.index_offset, r2,
                                                         out.counts_.data(), out.offsets_.data(), out.indices_);
  if (total > std::numeric_limits<std::uint32_t>::max())
    throw Error(detail::concat("neighbour list of ", total, " entries exceeds the 2^32-1 entries one list can hold (",
                               nq, " queries at radius ", radius, ")"));
  out.entries_ = total;
  out.pending_ = false;
}

bool resolve(Context& ctx, NeighborList& out) {
  if (!out.pending_) return true;
  out.pending_ = false;
  auto* staged = static_cast<unsigned long long*>(ctx.host_staging(sizeof(unsigned long long)));
  detail::copy_bytes(staged, MemorySpace::host, out.scratch_.data(), MemorySpace::device, sizeof(unsigned long long),
                     ctx.stream());
  ctx.synchronize();
  const unsigned long long total = *staged;
  if (total > std::numeric_limits<std::uint32_t>::max())
    throw Error(detail::concat("neighbour list of ", total, " entries exceeds the 2^32-1 entries one list can hold (",
                               out.rows_, " queries at radius ", out.radius_, ")"));
  out.entries_ = static_cast<std::size_t>(total);
  if (out.entries_ <= out.indices_.capacity()) {
    out.indices_.resize(out.entries_);
    return true;
  }
  // Grown with headroom (Buffer::resize adds 25%), then filled again from the same inputs.
  out.indices_.resize(out.entries_);
  out.enqueue_cuda_build(ctx, true);
  return false;
}

void find_neighbors(Context& ctx, QueryPoints queries, float radius, std::initializer_list<const CellGrid*> grids,
                    NeighborList& out) {
  find_neighbors_async(ctx, queries, radius, grids, out);
  resolve(ctx, out);
}

}  // namespace fgn
