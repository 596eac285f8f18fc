// The FGN update scheme (paper eqs. 18–26) applied from the networks' outputs, on either backend.
// Fluid row r ↔ particle first + r ↔ node r of graph 1.
#pragma once

#include <cstdint>

#include "fgn/config.hpp"
#include "fgn/detail/fgn_feature_ops.hpp"
#include "fgn/vec3.hpp"

namespace fgn::detail::fgn_step {

// a = prediction (de-standardised viscous part) + g;  v* = vⁿ + a dt (eq. 19);  x* = xⁿ + v* dt (eq. 20).
struct AdvectOp {
  const float* prediction;  // rows × 3, standardised
  features::Standardizer s;
  Vec3 g;
  float nu;
  float dt;
  std::uint32_t first;
  Vec3* x;
  Vec3* v;
  Vec3* accel;  // per fluid row: a_adv
  FGN_HD void operator()(std::uint32_t r) const {
    const float* y = prediction + 3 * static_cast<std::size_t>(r);
    const Vec3 a = g + nu * Vec3{s.inverse(0, y[0]), s.inverse(1, y[1]), s.inverse(2, y[2])};
    accel[r] = a;
    const std::uint32_t i = first + r;
    const Vec3 vs = v[i] + dt * a;
    v[i] = vs;
    x[i] = x[i] + dt * vs;
  }
};

// Δv = U (de-standardised, no offset: a sum over edges);  v** = v* + Δv (eq. 22);  x** = x* + Δv dt (eq. 23).
struct CollideOp {
  const float* prediction;  // node rows × 3
  features::Standardizer s;
  float dt;
  std::uint32_t first;
  Vec3* x;
  Vec3* v;
  Vec3* dv;  // per fluid row
  FGN_HD void operator()(std::uint32_t r) const {
    const float* y = prediction + 3 * static_cast<std::size_t>(r);
    const Vec3 d{y[0] * s.std[0], y[1] * s.std[1], y[2] * s.std[2]};
    dv[r] = d;
    const std::uint32_t i = first + r;
    v[i] += d;
    x[i] += dt * d;
  }
};

// p̂ of graph-2 node k to its particle, clamped at 0 (as MPS does); pressure was zeroed before.
// `scale` = dt_m/dt for a run at a step dt other than the training data's dt_m: the pressure whose
// correction −(dt/ρ)∇p is the trained step's velocity correction (the velocity change that removes
// a divergence does not depend on the step; the pressure that gives it scales as 1/dt). 1 at dt_m.
struct ScatterPressureOp {
  const float* prediction;  // nodes × 1
  const std::uint32_t* node_particle;
  features::Standardizer s;
  float scale;
  std::uint32_t first;  // node_particle counts from this particle
  float* pressure;
  FGN_HD void operator()(std::uint32_t k) const {
    const float p = scale * s.inverse(0, prediction[k]);
    pressure[first + node_particle[k]] = p > 0.f ? p : 0.f;
  }
};

}  // namespace fgn::detail::fgn_step
