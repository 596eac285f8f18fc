// Conjugate gradients: the driver for both backends and the CPU twin of cuda/conjugate_gradient_cuda.cu
// (the same Chronopoulos–Gear recurrence, iteration by iteration).
#include "fgn/detail/conjugate_gradient.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>

#include "fgn/detail/cg_cuda.hpp"
#include "fgn/error.hpp"

namespace fgn::detail {

ConjugateGradient::ConjugateGradient(MemorySpace space)
    : r_(space), u_(space), w_(space), m_(space), n_(space), z_(space), q_(space), s_(space), p_(space), dinv_(space),
      scalars_(space), status_(space), partials_(space), counter_(space) {}

CgVectors ConjugateGradient::vectors() {
  return {r_.data(), u_.data(), w_.data(), m_.data(), n_.data(), z_.data(), q_.data(), s_.data(), p_.data(),
          dinv_.data(), scalars_.data(), status_.data(), partials_.data(), counter_.data()};
}

void ConjugateGradient::reserve(std::uint32_t rows, int max_iterations) {
  for (Buffer<double>* b : {&r_, &u_, &w_, &m_, &n_, &z_, &q_, &s_, &p_, &dinv_}) b->resize(rows);
  scalars_.resize(static_cast<std::size_t>(max_iterations) + 2);
  status_.resize(1);
  // One partial (4 doubles) per block of 256 rows, at least one.
  partials_.resize(4 * (std::size_t{rows} / 256 + 2));
  if (counter_.size() == 0) {
    counter_.resize(1);
    counter_.fill_zero();
  }
}

namespace {

void spmv(const SparseRowsView& a, const double* in, double* out) {
#pragma omp parallel for schedule(static)
  for (std::int64_t r = 0; r < static_cast<std::int64_t>(a.rows); ++r)
    out[r] = spmv_row(a, static_cast<std::uint32_t>(r), in);
}

}  // namespace

CgResult ConjugateGradient::solve(Context& ctx, const SparseRowsView& a, const double* b, double* x,
                                  const CgSettings& settings) {
  FGN_EXPECTS(settings.max_iterations >= 1, "CG: max_iterations must be at least 1");
  FGN_EXPECTS(settings.tolerance > 0.0, "CG: tolerance must be positive");
  const std::uint32_t rows = a.rows;
  CgResult result;
  if (rows == 0) {
    result.converged = true;
    return result;
  }
  reserve(rows, settings.max_iterations);

  const CgVectors v = vectors();
  if (ctx.is_cuda()) {
#if defined(FGN_HAVE_CUDA)
    cuda::cg_setup_async(ctx, a, b, x, settings, v);
    auto* staged = static_cast<CgStatus*>(ctx.host_staging(sizeof(CgStatus)));
    // Iterations are enqueued in chunks; kernels of a chunk return at once after convergence, and the
    // host looks at the device's flag between chunks only.
    for (int it = 0; it < settings.max_iterations;) {
      const int last = std::min(it + std::max(1, settings.check_every), settings.max_iterations);
      cuda::cg_iterations_async(ctx, a, x, it, last, settings.max_iterations, v);
      it = last;
      copy_bytes(staged, MemorySpace::host, status_.data(), MemorySpace::device, sizeof(CgStatus), ctx.stream());
      ctx.synchronize();
      if (staged->done != 0) break;
    }
    cuda::cg_residual_async(ctx, a, b, x, v);
    copy_bytes(staged, MemorySpace::host, status_.data(), MemorySpace::device, sizeof(CgStatus), ctx.stream());
    ctx.synchronize();
    const CgStatus st = *staged;
    result.iterations = st.iterations;
    result.converged = st.done == 1;
    result.b_norm = std::sqrt(st.b_norm2);
    result.residual_norm = std::sqrt(st.residual2);
#else
    no_cuda_backend();
#endif
  } else {
    double *r = v.r, *u = v.u, *w = v.w, *m = v.m, *n = v.n, *z = v.z, *q = v.q, *s = v.s, *p = v.p, *dinv = v.dinv;
    CgScalars* sc = scalars_.data();
    const auto nrows = static_cast<std::int64_t>(rows);
    // Set-up: r = b − A x, u = M⁻¹ r, w = A u, m = M⁻¹ w and the scalars of iteration 0.
    spmv(a, x, n);
    double g = 0, d = 0, rr = 0, bb = 0;
#pragma omp parallel for schedule(static) reduction(+ : bb)
    for (std::int64_t i = 0; i < nrows; ++i) {
      dinv[i] = settings.jacobi ? 1.0 / a.diag[i] : 1.0;
      r[i] = b[i] - n[i];
      u[i] = dinv[i] * r[i];
      z[i] = q[i] = s[i] = p[i] = 0.0;
      bb += b[i] * b[i];
    }
    spmv(a, u, w);
#pragma omp parallel for schedule(static) reduction(+ : g, d, rr)
    for (std::int64_t i = 0; i < nrows; ++i) {
      m[i] = dinv[i] * w[i];
      g += r[i] * u[i];
      d += w[i] * u[i];
      rr += r[i] * r[i];
    }
    sc[0] = {g, d, rr, 0.0};
    const double threshold2 =
        settings.relative ? settings.tolerance * settings.tolerance * bb : settings.tolerance * settings.tolerance;
    int done = 0;
    const int it = cg_iterate(
        sc, threshold2, settings.max_iterations, [&] { spmv(a, m, n); },  // n_i = A m_i
        [&](double alpha, double beta) {
          double gi = 0, di = 0, ri = 0;
#pragma omp parallel for schedule(static) reduction(+ : gi, di, ri)
          for (std::int64_t i = 0; i < nrows; ++i) {
            const CgSums c = cg_update_row(v, static_cast<std::uint32_t>(i), alpha, beta, x);
            gi += c.gamma;
            di += c.delta;
            ri += c.rho;
          }
          return CgSums{gi, di, ri, 0.0};
        },
        done);
    spmv(a, x, n);
    double res2 = 0;
#pragma omp parallel for schedule(static) reduction(+ : res2)
    for (std::int64_t i = 0; i < nrows; ++i) res2 += (b[i] - n[i]) * (b[i] - n[i]);
    result.iterations = it;
    result.converged = done == 1;
    result.b_norm = std::sqrt(bb);
    result.residual_norm = std::sqrt(res2);
  }
  result.relative_residual = result.b_norm > 0.0 ? result.residual_norm / result.b_norm : 0.0;
  return result;
}

}  // namespace fgn::detail
