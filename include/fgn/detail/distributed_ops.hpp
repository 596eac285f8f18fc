// The operations of the distributed conjugate-gradient solve (host/distributed_mps.cpp) on either
// backend, each over a list of a rank's rows: the matrix-vector product and the recurrence of
// detail/conjugate_gradient.hpp on the rows a rank owns, and the gather and scatter of the halo
// entries it exchanges with the other ranks. Each row's share of the dot products is written out
// (terms[k]) and summed by detail::sum_terms (conjugate_gradient.hpp) in row order, so a run's sums
// do not depend on the backend's threads. (Their CUDA launchers: cuda/distributed_cuda.cu, declared
// where they are called.)
#pragma once

#include <cstdint>

#include "fgn/config.hpp"
#include "fgn/context.hpp"
#include "fgn/detail/conjugate_gradient.hpp"
#include "fgn/detail/parallel.hpp"

namespace fgn::detail::distributed {

// out[rows[k]] = (A in)_{rows[k]}.
struct SpmvRowsOp {
  SparseRowsView a;
  const std::uint32_t* rows;
  const double* in;
  double* out;
  FGN_HD void operator()(std::uint32_t k) const {
    const std::uint32_t i = rows[k];
    out[i] = spmv_row(a, i, in);
  }
};

// The set-up's first half on row i = rows[k] (nn = A x given): dinv, r = b − A x, u = M⁻¹ r;
// terms[k].gamma = b_i².
struct CgStartRowsOp {
  CgVectors v;
  SparseRowsView a;
  const std::uint32_t* rows;
  const double* b;
  bool jacobi;
  CgSums* terms;
  FGN_HD void operator()(std::uint32_t k) const {
    const std::uint32_t i = rows[k];
    v.dinv[i] = jacobi ? 1.0 / a.diag[i] : 1.0;
    v.r[i] = b[i] - v.n[i];
    v.u[i] = v.dinv[i] * v.r[i];
    terms[k] = {b[i] * b[i], 0.0, 0.0, 0.0};
  }
};

// Its second half (w = A u given): m = M⁻¹ w; terms[k]: (r, u), (w, u), (r, r) of row i.
struct CgStartSumsRowsOp {
  CgVectors v;
  const std::uint32_t* rows;
  CgSums* terms;
  FGN_HD void operator()(std::uint32_t k) const {
    const std::uint32_t i = rows[k];
    v.m[i] = v.dinv[i] * v.w[i];
    terms[k] = {v.r[i] * v.u[i], v.w[i] * v.u[i], v.r[i] * v.r[i], 0.0};
  }
};

// An iteration's update of row rows[k] (cg_update_row) and its share of the next dot products.
struct CgUpdateRowsOp {
  CgVectors v;
  const std::uint32_t* rows;
  double alpha, beta;
  double* x;
  CgSums* terms;
  FGN_HD void operator()(std::uint32_t k) const { terms[k] = cg_update_row(v, rows[k], alpha, beta, x); }
};

// terms[k].gamma = (b − nn)² of row rows[k] (nn = A x given): the true residual's share.
struct ResidualRowsOp {
  const std::uint32_t* rows;
  const double* b;
  const double* nn;
  CgSums* terms;
  FGN_HD void operator()(std::uint32_t k) const {
    const std::uint32_t i = rows[k];
    const double d = b[i] - nn[i];
    terms[k] = {d * d, 0.0, 0.0, 0.0};
  }
};

// Halo entries: out[k] = v[rows[k]] (to send), v[rows[k]] = in[k] (received).
struct GatherRowsOp {
  const std::uint32_t* rows;
  const double* v;
  double* out;
  FGN_HD void operator()(std::uint32_t k) const { out[k] = v[rows[k]]; }
};
struct ScatterRowsOp {
  const std::uint32_t* rows;
  const double* in;
  double* v;
  FGN_HD void operator()(std::uint32_t k) const { v[rows[k]] = in[k]; }
};

// Pressures of the solver rows as doubles for the halo (pd[r] = p[first + r]), and back for the
// rows received (p[first + rows[k]] = pd[rows[k]]).
struct PressureToDoubleOp {
  const float* p;
  std::uint32_t first;
  double* pd;
  FGN_HD void operator()(std::uint32_t r) const { pd[r] = static_cast<double>(p[first + r]); }
};
struct PressureFromDoubleRowsOp {
  const std::uint32_t* rows;
  const double* pd;
  std::uint32_t first;
  float* p;
  FGN_HD void operator()(std::uint32_t k) const {
    const std::uint32_t r = rows[k];
    p[first + r] = static_cast<float>(pd[r]);
  }
};

}  // namespace fgn::detail::distributed
