// Preconditioned conjugate gradients for the pressure Poisson equation, on both backends.
//
// Chronopoulos–Gear variant: one sparse matrix-vector product and one fused pass of vector updates
// and dot products per iteration (the three dot products of an iteration are computed together), so
// an iteration is two kernels on the GPU and needs no host synchronisation. Convergence is decided on
// the device; the host looks at it every `check_every` iterations. Vectors and dot products are in
// double precision (the matrix in float), which keeps the true residual at the level the recurrence
// reports; the true residual ‖b − A x‖ is recomputed once at the end and returned.
//
// Matrix layout ("compressed rows with gaps"): row r has row_len[r] off-diagonal entries starting at
// row_start[r]; entry k holds a column index and a value v, and (A x)_r = diag_r x_r − Σ_k v_k x_col_k.
#pragma once

#include <cmath>
#include <cstdint>

#include "fgn/buffer.hpp"
#include "fgn/config.hpp"
#include "fgn/context.hpp"
#include "fgn/detail/runtime.hpp"

namespace fgn::detail {

struct SparseRowsView {
  std::uint32_t rows = 0;
  const std::uint32_t* row_start = nullptr;
  const std::uint32_t* row_len = nullptr;
  const std::uint32_t* cols = nullptr;
  const float* vals = nullptr;
  const double* diag = nullptr;
};

// (A v)_r, summed in entry order.
FGN_HD FGN_FORCEINLINE double spmv_row(const SparseRowsView& a, std::uint32_t r, const double* v) {
  double s = 0.0;
  const std::uint32_t start = a.row_start[r], len = a.row_len[r];
  for (std::uint32_t k = 0; k < len; ++k) s += static_cast<double>(a.vals[start + k]) * v[a.cols[start + k]];
  return a.diag[r] * v[r] - s;
}

struct CgSettings {
  double tolerance = 1e-5;
  bool relative = true;   // stop when ‖r‖ ≤ tolerance ‖b‖ (else ‖r‖ ≤ tolerance)
  int max_iterations = 100;
  bool jacobi = true;     // diagonal preconditioner
  int check_every = 8;    // iterations between host checks of the device's convergence flag
};

struct CgResult {
  int iterations = 0;
  bool converged = false;
  double b_norm = 0.0;
  double residual_norm = 0.0;       // ‖b − A x‖ recomputed from the solution
  double relative_residual = 0.0;   // residual_norm / b_norm (0 when b = 0)
};

// Per-iteration scalars of the recurrence, on the device (or host) of the context.
struct CgScalars {
  double gamma = 0.0;  // (r_i, u_i), u = M⁻¹ r
  double delta = 0.0;  // (w_i, u_i), w = A u
  double rho = 0.0;    // (r_i, r_i)
  double alpha = 0.0;  // step length used to reach iteration i + 1
};

struct CgStatus {
  int done = 0;        // 1: converged, 2: iteration cap, 3: breakdown
  int iterations = 0;
  double threshold2 = 0.0;  // stop when ρ ≤ threshold2
  double b_norm2 = 0.0;
  double residual2 = 0.0;   // ‖b − A x‖² of the solution, recomputed at the end
};

// The recurrence's vectors and scalars (all in one memory space).
struct CgVectors {
  double *r, *u, *w, *m, *n, *z, *q, *s, *p, *dinv;
  CgScalars* scalars;
  CgStatus* status;
  double* partials;
  unsigned int* counter;
};

// α_i and β_i of iteration i (Ghysels & Vanroose 2014, Alg. 2, lines 7–8); false on breakdown (a
// non-positive or non-finite denominator).
FGN_HD FGN_FORCEINLINE bool cg_step_lengths(const CgScalars* sc, int i, double& alpha, double& beta) {
  const double g = sc[i].gamma;
  double denom;
  if (i == 0) {
    beta = 0.0;
    denom = sc[0].delta;
  } else {
    beta = g / sc[i - 1].gamma;
    denom = sc[i].delta - beta * g / sc[i - 1].alpha;
  }
  alpha = g / denom;
  return denom > 0.0 && std::isfinite(alpha) && std::isfinite(beta);
}

struct CgSums {
  double gamma = 0.0, delta = 0.0, rho = 0.0, extra = 0.0;
};

// Lines 9–16 of the recurrence for row i, plus m = M⁻¹ w; returns row i's share of the next
// iteration's dot products (r, u), (w, u), (r, r).
FGN_HD FGN_FORCEINLINE CgSums cg_update_row(const CgVectors& v, std::uint32_t i, double alpha, double beta, double* x) {
  const double z = v.n[i] + beta * v.z[i];
  const double q = v.m[i] + beta * v.q[i];
  const double s = v.w[i] + beta * v.s[i];
  const double p = v.u[i] + beta * v.p[i];
  v.z[i] = z;
  v.q[i] = q;
  v.s[i] = s;
  v.p[i] = p;
  x[i] += alpha * p;
  const double r = v.r[i] - alpha * s;
  const double u = v.u[i] - alpha * q;
  const double w = v.w[i] - alpha * z;
  v.r[i] = r;
  v.u[i] = u;
  v.w[i] = w;
  v.m[i] = v.dinv[i] * w;
  return {r * u, w * u, r * r, 0.0};
}

// The recurrence's iterations driven from the host (the CPU solve and the distributed one): from the
// scalars of iteration 0 in sc[0], each iteration calls product() (n = A m), then update(α, β),
// which applies cg_update_row to every row and returns the summed CgSums of the next iteration.
// Stops when ρ ≤ threshold2 (done 1), at max_iterations (2) or on breakdown (3); sc holds
// max_iterations + 2 entries. Returns the iterations taken.
template <class Product, class Update>
int cg_iterate(CgScalars* sc, double threshold2, int max_iterations, Product&& product, Update&& update, int& done) {
  done = sc[0].rho <= threshold2 ? 1 : 0;
  int it = 0;
  while (!done) {
    product();
    double alpha, beta;
    if (!cg_step_lengths(sc, it, alpha, beta)) {
      done = 3;
      break;
    }
    const CgSums c = update(alpha, beta);
    sc[it].alpha = alpha;
    sc[it + 1] = {c.gamma, c.delta, c.rho, 0.0};
    ++it;
    if (c.rho <= threshold2) done = 1;
    else if (it >= max_iterations) done = 2;
  }
  return it;
}

class ConjugateGradient {
 public:
  explicit ConjugateGradient(MemorySpace space);
  // Solves A x = b; x holds the initial guess on entry and the solution on return. b, x: a.rows
  // entries in the context's memory space. Synchronises (it returns the iteration count).
  CgResult solve(Context& ctx, const SparseRowsView& a, const double* b, double* x, const CgSettings& settings);

 private:
  void reserve(std::uint32_t rows, int max_iterations);
  CgVectors vectors();
  Buffer<double> r_, u_, w_, m_, n_, z_, q_, s_, p_, dinv_;
  Buffer<CgScalars> scalars_;
  Buffer<CgStatus> status_;
  Buffer<double> partials_;
  Buffer<unsigned int> counter_;
};

}  // namespace fgn::detail

namespace fgn::detail::cuda {
// Σ_k terms[k] (each component), added on the device in a fixed order; the result is written to
// the host (synchronises the context's stream). cuda/conjugate_gradient_cuda.cu.
CgSums sum_terms(Context& ctx, const CgSums* terms, std::uint32_t n);
}  // namespace fgn::detail::cuda

namespace fgn::detail {

// Σ_k terms[k] (terms in the context's memory), each component summed in k order on the CPU (as a
// sequential loop would) and in a fixed order on the GPU: a rerun gives the same bits. Synchronises.
inline CgSums sum_terms(Context& ctx, const CgSums* terms, std::uint32_t n) {
  if (ctx.is_cuda()) {
    CgSums out;
    FGN_CUDA_CALL(out = cuda::sum_terms(ctx, terms, n));
    return out;
  }
  CgSums s;
  for (std::uint32_t k = 0; k < n; ++k) {
    s.gamma += terms[k].gamma;
    s.delta += terms[k].delta;
    s.rho += terms[k].rho;
  }
  return s;
}

}  // namespace fgn::detail
