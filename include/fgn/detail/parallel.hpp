// One loop body, two backends: parallel_for runs an operation (a functor with an FGN_HD
// `operator()(std::uint32_t i) const`) over [0, n) as an OpenMP loop on the CPU or as a CUDA kernel
// (one thread per index) on the GPU. Formulas are written once, as such operations.
//
// Loops over the entries of compressed sparse rows (row r holds entries offsets[r] .. offsets[r+1]),
// on the GPU a warp per row with its lanes on consecutive entries (so the entries are read and
// written coalesced), on the CPU a row per iteration:
//  - parallel_for_entries: op(r, e) for every entry e of every row r;
//  - count_kept / compact_kept, a filter in two passes: counts[op.out_row(r)] = the number of
//    entries e of row r with op.keep(r, e, aux); then op.emit(r, e, w, aux) for each of them, with
//    w = out_offsets[op.out_row(r)] + its rank among the row's kept entries (entry order). Rows whose
//    out_row is no_index are skipped. aux is a float that keep hands to emit.
//
// A CUDA launch of an operation type needs its launcher instantiated in a .cu file:
//   declare where parallel_for is called:  FGN_DECLARE_CUDA_FOR_EACH(MyOp)
//   define in cuda/<module>_cuda.cu:       FGN_DEFINE_CUDA_FOR_EACH(MyOp)  (after cuda/parallel_cuda.cuh)
// (FGN_DECLARE/DEFINE_CUDA_FOR_ENTRIES for parallel_for_entries, _FILTER_ROWS for the filter.)
#pragma once

#include <cstddef>
#include <cstdint>

#include "fgn/context.hpp"
#include "fgn/detail/runtime.hpp"

namespace fgn::detail::cuda {
// Specialised per operation type by the FGN_DECLARE_CUDA_* macros (a class template, so the name is
// looked up where parallel_for is instantiated, after the declarations).
template <class Op>
struct ForEach;
template <class Op>
struct Max;
template <class Op>
struct Count;
template <class Op>
struct ForEntries;
template <class Op>
struct FilterRows;
}  // namespace fgn::detail::cuda

#define FGN_DECLARE_CUDA_FOR_EACH(Op)                               \
  namespace fgn::detail::cuda {                                     \
  template <>                                                       \
  struct ForEach<Op> {                                              \
    static void run(Context& ctx, std::uint32_t n, const Op& op);   \
  };                                                                \
  }

#define FGN_DECLARE_CUDA_FOR_ENTRIES(Op)                                                             \
  namespace fgn::detail::cuda {                                                                     \
  template <>                                                                                       \
  struct ForEntries<Op> {                                                                           \
    static void run(Context& ctx, std::uint32_t rows, const std::uint32_t* offsets, const Op& op);  \
  };                                                                                                \
  }
#define FGN_DECLARE_CUDA_FILTER_ROWS(Op)                                                                  \
  namespace fgn::detail::cuda {                                                                          \
  template <>                                                                                            \
  struct FilterRows<Op> {                                                                                \
    static void count(Context& ctx, std::uint32_t rows, const std::uint32_t* offsets, const Op& op,      \
                      std::uint32_t* counts);                                                            \
    static void compact(Context& ctx, std::uint32_t rows, const std::uint32_t* offsets, const Op& op,    \
                        const std::uint32_t* out_offsets);                                               \
  };                                                                                                     \
  }

// Reductions: an operation whose operator()(i) returns a value; parallel_max takes the largest of
// non-negative floats (+inf included), parallel_count sums unsigned integers. The result is written to
// *out in the context's memory space (enqueued only on the GPU).
#define FGN_DECLARE_CUDA_MAX(Op)                                                \
  namespace fgn::detail::cuda {                                                 \
  template <>                                                                   \
  struct Max<Op> {                                                              \
    static void run(Context& ctx, std::uint32_t n, const Op& op, float* out);   \
  };                                                                            \
  }
#define FGN_DECLARE_CUDA_COUNT(Op)                                                      \
  namespace fgn::detail::cuda {                                                       \
  template <>                                                                         \
  struct Count<Op> {                                                                  \
    static void run(Context& ctx, std::uint32_t n, const Op& op, std::uint32_t* out); \
  };                                                                                  \
  }

namespace fgn::detail {

template <class Op>
void parallel_max(Context& ctx, std::size_t n, const Op& op, float* out) {
  if (ctx.is_cuda()) {
    FGN_CUDA_CALL(cuda::Max<Op>::run(ctx, static_cast<std::uint32_t>(n), op, out));
    return;
  }
  float m = 0.f;
#pragma omp parallel for schedule(static) reduction(max : m)
  for (std::int64_t i = 0; i < static_cast<std::int64_t>(n); ++i) {
    const float v = op(static_cast<std::uint32_t>(i));
    m = v > m ? v : m;
  }
  *out = m;
}

template <class Op>
void parallel_count(Context& ctx, std::size_t n, const Op& op, std::uint32_t* out) {
  if (ctx.is_cuda()) {
    FGN_CUDA_CALL(cuda::Count<Op>::run(ctx, static_cast<std::uint32_t>(n), op, out));
    return;
  }
  std::uint64_t c = 0;
#pragma omp parallel for schedule(static) reduction(+ : c)
  for (std::int64_t i = 0; i < static_cast<std::int64_t>(n); ++i) c += op(static_cast<std::uint32_t>(i));
  *out = static_cast<std::uint32_t>(c);
}

// The CPU half of parallel_for (for operations whose GPU launch is written separately).
template <class Op>
void parallel_for_cpu(std::size_t n, const Op& op) {
#pragma omp parallel for schedule(static)
  for (std::int64_t i = 0; i < static_cast<std::int64_t>(n); ++i) op(static_cast<std::uint32_t>(i));
}

template <class Op>
void parallel_for(Context& ctx, std::size_t n, const Op& op) {
  if (n == 0) return;
  if (ctx.is_cuda()) {
    FGN_CUDA_CALL(cuda::ForEach<Op>::run(ctx, static_cast<std::uint32_t>(n), op));
  } else {
    parallel_for_cpu(n, op);
  }
}

template <class Op>
void parallel_for_entries(Context& ctx, std::size_t rows, const std::uint32_t* offsets, const Op& op) {
  if (rows == 0) return;
  if (ctx.is_cuda()) {
    FGN_CUDA_CALL(cuda::ForEntries<Op>::run(ctx, static_cast<std::uint32_t>(rows), offsets, op));
    return;
  }
  parallel_for_cpu(rows, [&](std::uint32_t r) {
    for (std::uint32_t e = offsets[r]; e < offsets[r + 1]; ++e) op(r, e);
  });
}

// The CPU filter: one pass per row, counting (fill false) or emitting (fill true).
template <bool Fill, class Op>
void filter_rows_cpu(std::size_t rows, const std::uint32_t* offsets, const Op& op, std::uint32_t* counts,
                     const std::uint32_t* out_offsets) {
  parallel_for_cpu(rows, [&](std::uint32_t r) {
    const std::uint32_t o = op.out_row(r);
    if (o == 0xFFFFFFFFu) return;  // no_index: a skipped row
    std::uint32_t w = Fill ? out_offsets[o] : 0u;
    for (std::uint32_t e = offsets[r]; e < offsets[r + 1]; ++e) {
      float aux = 0.f;
      if (!op.keep(r, e, aux)) continue;
      if (Fill) op.emit(r, e, w, aux);
      ++w;
    }
    if (!Fill) counts[o] = w;
  });
}

template <class Op>
void count_kept(Context& ctx, std::size_t rows, const std::uint32_t* offsets, const Op& op, std::uint32_t* counts) {
  if (rows == 0) return;
  if (ctx.is_cuda()) {
    FGN_CUDA_CALL(cuda::FilterRows<Op>::count(ctx, static_cast<std::uint32_t>(rows), offsets, op, counts));
    return;
  }
  filter_rows_cpu<false>(rows, offsets, op, counts, nullptr);
}

template <class Op>
void compact_kept(Context& ctx, std::size_t rows, const std::uint32_t* offsets, const Op& op,
                  const std::uint32_t* out_offsets) {
  if (rows == 0) return;
  if (ctx.is_cuda()) {
    FGN_CUDA_CALL(cuda::FilterRows<Op>::compact(ctx, static_cast<std::uint32_t>(rows), offsets, op, out_offsets));
    return;
  }
  filter_rows_cpu<true>(rows, offsets, op, nullptr, out_offsets);
}

}  // namespace fgn::detail
