// One loop body, two backends: parallel_for runs an operation (a functor with an FGN_HD
// `operator()(std::uint32_t i) const`) over [0, n) as an OpenMP loop on the CPU or as a CUDA kernel
// (one thread per index) on the GPU. Formulas are written once, as such operations.
//
// A CUDA launch of an operation type needs its launcher instantiated in a .cu file:
//   declare where parallel_for is called:  FGN_DECLARE_CUDA_FOR_EACH(MyOp)
//   define in cuda/<module>_cuda.cu:       FGN_DEFINE_CUDA_FOR_EACH(MyOp)  (after cuda/parallel_cuda.cuh)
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
}  // namespace fgn::detail::cuda

#define FGN_DECLARE_CUDA_FOR_EACH(Op)                               \
  namespace fgn::detail::cuda {                                     \
  template <>                                                       \
  struct ForEach<Op> {                                              \
    static void run(Context& ctx, std::uint32_t n, const Op& op);   \
  };                                                                \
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

}  // namespace fgn::detail
