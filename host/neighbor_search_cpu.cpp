// CPU twin of cuda/neighbor_search_cuda.cu: the same cell keys, the same stable order (a counting sort
// gives the permutation the GPU's sorts, by counting or by radix sort, give), the same cells,
// predicate and order of entries as the walk both share (detail::for_each_neighbor).
#include <algorithm>
#include <cstring>
#include <exception>
#include <limits>
#include <vector>

#if defined(__x86_64__)
#include <immintrin.h>
#endif

#include "cpu_isa.hpp"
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

namespace {

// The candidates of a query in one grid: the stencil rows of detail::for_each_neighbor (z-major
// then y, each row's cells contiguous in cell order), as ranges of the grid's sorted points.
struct StencilRanges {
  std::uint32_t begin[9], end[9];
  int count = 0;
  std::uint32_t candidates = 0;
};

StencilRanges stencil_ranges(const GridView& g, Vec3 q) {
  StencilRanges r;
  detail::for_each_stencil_row(g, q, [&](std::uint32_t begin, std::uint32_t end) {
    r.begin[r.count] = begin;
    r.end[r.count] = end;
    r.candidates += end - begin;
    ++r.count;
  });
  return r;
}

// Appends the neighbours among the candidates to out from position n (out has room for all the
// candidates and 16 more) and returns the new end; for_each_neighbor's predicate, in its order.
// Every candidate is written and the end advances only for a neighbour: no branch on the data.
std::size_t append_neighbors(const GridView& g, const StencilRanges& r, Vec3 q, std::uint32_t self, float r2,
                             std::uint32_t* out, std::size_t n) {
  for (int s = 0; s < r.count; ++s) {
    for (std::uint32_t k = r.begin[s]; k < r.end[s]; ++k) {
      const Float4 p = g.points[k];
      const std::uint32_t j = bits_from_float(p.w);
      out[n] = j;
      n += static_cast<std::size_t>((j != self) & (distance2(xyz(p), q) < r2));
    }
  }
  return n;
}

#if FGN_CPU_X86
// The same with 16 candidates at a time: their coordinates gathered from the points by permutes,
// distance2 evaluated as the scalar code does it (each product and sum rounded, in its order), the
// neighbours compressed into place in candidate order.
FGN_TARGET_AVX512 std::size_t append_neighbors_avx512(const GridView& g, const StencilRanges& r, Vec3 q,
                                                      std::uint32_t self, float r2, std::uint32_t* out,
                                                      std::size_t n) {
  // Four registers hold 16 points (x y z w each); pair them into x and y, z and w of 8 points,
  // then into x, y, z, w of 16.
  const __m512i pair_xy = _mm512_setr_epi32(0, 4, 8, 12, 16, 20, 24, 28, 1, 5, 9, 13, 17, 21, 25, 29);
  const __m512i pair_zw = _mm512_setr_epi32(2, 6, 10, 14, 18, 22, 26, 30, 3, 7, 11, 15, 19, 23, 27, 31);
  const __m512i low = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 16, 17, 18, 19, 20, 21, 22, 23);
  const __m512i high = _mm512_setr_epi32(8, 9, 10, 11, 12, 13, 14, 15, 24, 25, 26, 27, 28, 29, 30, 31);
  const __m512 qx = _mm512_set1_ps(q.x), qy = _mm512_set1_ps(q.y), qz = _mm512_set1_ps(q.z);
  const __m512 rr = _mm512_set1_ps(r2);
  const __m512i me = _mm512_set1_epi32(static_cast<int>(self));
  for (int s = 0; s < r.count; ++s) {
    for (std::uint32_t k = r.begin[s]; k < r.end[s]; k += 16) {
      const std::uint32_t left = std::min<std::uint32_t>(16, r.end[s] - k);
      const auto lanes = static_cast<__mmask16>((1u << left) - 1u);
      const float* p = reinterpret_cast<const float*>(g.points + k);
      // Point i's four floats are lanes 4 (i mod 4) .. of register i / 4; lanes past the end read nothing.
      __m512 part[4];
      for (unsigned i = 0; i < 4; ++i) {
        const unsigned valid = left > 4 * i ? std::min(4u, left - 4 * i) : 0u;
        part[i] = _mm512_maskz_loadu_ps(static_cast<__mmask16>((1u << (4 * valid)) - 1u), p + 16 * i);
      }
      const __m512 a = part[0], b = part[1], c = part[2], d = part[3];
      const __m512 ab_xy = _mm512_permutex2var_ps(a, pair_xy, b), ab_zw = _mm512_permutex2var_ps(a, pair_zw, b);
      const __m512 cd_xy = _mm512_permutex2var_ps(c, pair_xy, d), cd_zw = _mm512_permutex2var_ps(c, pair_zw, d);
      const __m512 x = _mm512_permutex2var_ps(ab_xy, low, cd_xy), y = _mm512_permutex2var_ps(ab_xy, high, cd_xy);
      const __m512 z = _mm512_permutex2var_ps(ab_zw, low, cd_zw);
      const __m512i j = _mm512_castps_si512(_mm512_permutex2var_ps(ab_zw, high, cd_zw));
      const __m512 dx = _mm512_sub_ps(x, qx), dy = _mm512_sub_ps(y, qy), dz = _mm512_sub_ps(z, qz);
      const __m512 d2 = _mm512_add_ps(_mm512_add_ps(_mm512_mul_ps(dx, dx), _mm512_mul_ps(dy, dy)), _mm512_mul_ps(dz, dz));
      const __mmask16 keep = _mm512_mask_cmp_ps_mask(_mm512_mask_cmpneq_epi32_mask(lanes, j, me), d2, rr, _CMP_LT_OQ);
      _mm512_storeu_si512(out + n, _mm512_maskz_compress_epi32(keep, j));
      n += static_cast<std::size_t>(__builtin_popcount(keep));
    }
  }
  return n;
}
#endif

}  // namespace

std::size_t build_neighbors(const GridSetView& grids, const Vec3* q, std::uint32_t nq, std::uint32_t q_offset, float r2,
                            std::uint32_t* counts, std::uint32_t* offsets, Buffer<std::uint32_t>& indices) {
  // Blocks of queries are walked in parallel, each into its thread's local list; their entries are
  // then appended to the list in block order (an ordered section: the offsets are a running sum
  // over the blocks). The list grows there when it must (nothing else touches it then).
  constexpr std::int64_t block = 128;
  const std::int64_t blocks = (static_cast<std::int64_t>(nq) + block - 1) / block;
  std::size_t total = 0;
  std::exception_ptr failure;
  indices.resize(indices.capacity());
  [[maybe_unused]] const bool avx512 = isa_in_use() == Isa::avx512;
#pragma omp parallel
  {
    std::vector<std::uint32_t> local;
#pragma omp for schedule(dynamic, 1) ordered
    for (std::int64_t b = 0; b < blocks; ++b) {
      const std::int64_t begin = b * block, end = std::min<std::int64_t>(nq, begin + block);
      std::size_t used = 0;
      for (std::int64_t i = begin; i < end; ++i) {
        const std::uint32_t self = q_offset == no_index ? no_index : q_offset + static_cast<std::uint32_t>(i);
        const std::size_t before = used;
        for (int s = 0; s < grids.count; ++s) {
          const GridView& g = grids.grids[s];
          const StencilRanges r = stencil_ranges(g, q[i]);
          if (local.size() < used + r.candidates + 16) local.resize(2 * (used + r.candidates + 16));
#if FGN_CPU_X86
          if (avx512) {
            used = append_neighbors_avx512(g, r, q[i], self, r2, local.data(), used);
            continue;
          }
#endif
          used = append_neighbors(g, r, q[i], self, r2, local.data(), used);
        }
        counts[i] = static_cast<std::uint32_t>(used - before);
      }
#pragma omp ordered
      {
        // A list beyond 2^32 − 1 entries is only counted (the caller reports it); a failure to grow
        // is rethrown after the parallel region.
        if (!failure && total + used <= std::numeric_limits<std::uint32_t>::max()) {
          try {
            if (total + used > indices.size()) {
              // Room for the whole list as extrapolated from the blocks so far.
              const std::size_t estimate =
                  (total + used) / static_cast<std::size_t>(b + 1) * static_cast<std::size_t>(blocks);
              indices.resize_preserve(total);
              indices.resize_preserve(std::max(total + used, estimate));
            }
            std::copy(local.data(), local.data() + used, indices.data() + total);
          } catch (...) {
            failure = std::current_exception();
          }
        }
        for (std::int64_t i = begin; i < end; ++i) {
          offsets[i] = static_cast<std::uint32_t>(std::min<std::size_t>(total, std::numeric_limits<std::uint32_t>::max()));
          total += counts[i];
        }
      }
    }
  }
  if (failure) std::rethrow_exception(failure);
  offsets[nq] = static_cast<std::uint32_t>(std::min<std::size_t>(total, std::numeric_limits<std::uint32_t>::max()));
  indices.resize(std::min<std::size_t>(total, indices.size()));
  return total;
}

}  // namespace fgn::detail::cpu
