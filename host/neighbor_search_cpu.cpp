// CPU twin of cuda/neighbor_search_cuda.cu: the same cell keys, the same stable order (a counting sort
// gives the permutation the GPU's stable radix sort gives), the same walk (detail::for_each_neighbor).
#include <cstring>
#include <vector>

#include "fgn/detail/neighbor_search_impl.hpp"

namespace fgn::detail::cpu {

void bin_points(const GridSpec& spec, const Vec3* points, std::uint32_t n, std::uint32_t index_offset, BinArrays a) {
  const std::size_t cells = spec.num_cells();
  std::memset(a.cell_begin, 0, (cells + 1) * sizeof(std::uint32_t));
#pragma omp parallel for schedule(static)
  for (std::int64_t i = 0; i < static_cast<std::int64_t>(n); ++i) a.keys[i] = cell_index(spec, cell_of(spec, points[i]));
  // Counting sort: histogram, exclusive scan (= first point of each cell), stable scatter.
  for (std::uint32_t i = 0; i < n; ++i) ++a.cell_begin[a.keys[i] + 1];
  for (std::size_t c = 0; c < cells; ++c) a.cell_begin[c + 1] += a.cell_begin[c];
  std::vector<std::uint32_t> cursor(a.cell_begin, a.cell_begin + cells);
  for (std::uint32_t i = 0; i < n; ++i) a.order_sorted[cursor[a.keys[i]]++] = i;
#pragma omp parallel for schedule(static)
  for (std::int64_t k = 0; k < static_cast<std::int64_t>(n); ++k) {
    const std::uint32_t i = a.order_sorted[k];
    const Vec3 p = points[i];
    a.keys_sorted[k] = a.keys[i];
    a.points_sorted[k] = {p.x, p.y, p.z, float_from_bits(index_offset + i)};
  }
}

unsigned long long count_neighbors(const GridSetView& grids, const Vec3* q, std::uint32_t nq, std::uint32_t q_offset,
                                   float r2, std::uint32_t* counts) {
  unsigned long long total = 0;
#pragma omp parallel for schedule(dynamic, 256) reduction(+ : total)
  for (std::int64_t i = 0; i < static_cast<std::int64_t>(nq); ++i) {
    const std::uint32_t self = q_offset == no_index ? no_index : q_offset + static_cast<std::uint32_t>(i);
    std::uint32_t c = 0;
    for_each_neighbor(grids, q[i], self, r2, [&](std::uint32_t, const Float4&) { ++c; });
    counts[i] = c;
    total += c;
  }
  return total;
}

void fill_neighbors(const GridSetView& grids, const Vec3* q, std::uint32_t nq, std::uint32_t q_offset, float r2,
                    const std::uint32_t* offsets, std::uint32_t* indices) {
#pragma omp parallel for schedule(dynamic, 256)
  for (std::int64_t i = 0; i < static_cast<std::int64_t>(nq); ++i) {
    const std::uint32_t self = q_offset == no_index ? no_index : q_offset + static_cast<std::uint32_t>(i);
    std::uint32_t w = offsets[i];
    for_each_neighbor(grids, q[i], self, r2, [&](std::uint32_t j, const Float4&) { indices[w++] = j; });
  }
}

}  // namespace fgn::detail::cpu
