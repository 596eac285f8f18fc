// The pressure net's residual loss term (TrainSettings::residual_weight, training.hpp) as operations on
// either backend, over an MPS pressure equation in PressureEquation's layout (evaluation.hpp): solver
// row r is particle first + r, the unknowns U are the rows with unknown[r] != 0. With p̂ the network's
// pressures on the solver rows (0 on unknowns without a node) and e = A p̂ − b on U (0 elsewhere):
//   R = ‖e‖² / ‖b‖²,   dR/dp̂ = 2 Aᵀe / ‖b‖² = 2 A e / ‖b‖²   (A_UU is symmetric, bit for bit),
// and a node k whose particle is an unknown row r gets α dR/dout_k = α (dR/dp̂)_r out_std.
// (CUDA launchers: cuda/pressure_residual_cuda.cu, declared in host/evaluation.cpp.)
#pragma once

#include <cstdint>

#include "fgn/config.hpp"
#include "fgn/detail/conjugate_gradient.hpp"

namespace fgn::detail::residual {

// Node k: its particle's solver row (−1 where that is not an unknown) and there p̂ = out_k out_std + out_mean.
struct NodePressureOp {
  const std::uint32_t* node_particle;
  const float* out;
  const std::uint8_t* unknown;
  std::uint32_t first, rows;
  float out_mean, out_std;
  double* p;
  std::int32_t* row_of;
  FGN_HD void operator()(std::uint32_t k) const {
    const std::uint32_t i = node_particle[k];
    std::int32_t r = -1;
    if (i >= first && i - first < rows && unknown[i - first]) {
      r = static_cast<std::int32_t>(i - first);
      p[r] = static_cast<double>(out[k]) * out_std + out_mean;
    }
    row_of[k] = r;
  }
};

// Row r: e_r = (A p̂ − b)_r on an unknown, 0 elsewhere; terms[r] = {e_r², b_r², 0} (zeros off U).
struct ResidualRowOp {
  SparseRowsView a;
  const std::uint8_t* unknown;
  const double* b;
  const double* p;
  double* e;
  CgSums* terms;
  FGN_HD void operator()(std::uint32_t r) const {
    double er = 0.0, br = 0.0;
    if (unknown[r]) {
      br = b[r];
      er = spmv_row(a, r, p) - br;
    }
    e[r] = er;
    terms[r] = {er * er, br * br, 0.0, 0.0};
  }
};

// Node k on unknown row r: dout_k += scale (A e)_r, scale = 2 α out_std / ‖b‖².
struct AddResidualGradientOp {
  SparseRowsView a;
  const double* e;
  const std::int32_t* row_of;
  double scale;
  float* dout;
  FGN_HD void operator()(std::uint32_t k) const {
    const std::int32_t r = row_of[k];
    if (r >= 0) dout[k] += static_cast<float>(scale * spmv_row(a, static_cast<std::uint32_t>(r), e));
  }
};

}  // namespace fgn::detail::residual
