// CUDA entry points of the conjugate-gradient solver (cuda/conjugate_gradient_cuda.cu).
#pragma once

#include "fgn/detail/conjugate_gradient.hpp"

namespace fgn::detail::cuda {

// Enqueues the set-up: dinv, r = b − A x, u = M⁻¹ r, w = A u, m = M⁻¹ w, the scalars of iteration 0,
// the stopping threshold, zeroed recurrence vectors.
void cg_setup_async(Context& ctx, const SparseRowsView& a, const double* b, const double* x, const CgSettings& s,
                    const CgVectors& v);
// Enqueues iterations [first, last).
void cg_iterations_async(Context& ctx, const SparseRowsView& a, double* x, int first, int last, int max_iterations,
                         const CgVectors& v);
// ‖b − A x‖², enqueued; written to status->residual2.
void cg_residual_async(Context& ctx, const SparseRowsView& a, const double* b, const double* x, const CgVectors& v);

}  // namespace fgn::detail::cuda
