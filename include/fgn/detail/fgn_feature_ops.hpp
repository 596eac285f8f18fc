// Input features and targets of the three networks (nn/model.hpp names them), computed per node or
// edge from particle-level arrays on either backend; shared by training and inference, so both see
// exactly the same numbers.
#pragma once

#include <cmath>
#include <cstdint>
#include <vector>

#include "fgn/config.hpp"
#include "fgn/particles.hpp"
#include "fgn/vec3.hpp"

namespace fgn::detail::features {

inline constexpr int max_columns = 8;

// (value − mean) / std per column, or its inverse.
struct Standardizer {
  float mean[max_columns] = {};
  float inv_std[max_columns] = {1, 1, 1, 1, 1, 1, 1, 1};
  float std[max_columns] = {1, 1, 1, 1, 1, 1, 1, 1};
  FGN_HD float forward(int c, float v) const { return (v - mean[c]) * inv_std[c]; }
  FGN_HD float inverse(int c, float v) const { return v * std[c] + mean[c]; }
};

// From a model's standardisation constants (host).
inline Standardizer make_standardizer(const std::vector<float>& mean, const std::vector<float>& stdv) {
  Standardizer s;
  for (std::size_t c = 0; c < mean.size() && c < static_cast<std::size_t>(max_columns); ++c) {
    s.mean[c] = mean[c];
    s.std[c] = stdv[c];
    s.inv_std[c] = 1.f / stdv[c];
  }
  return s;
}

// Advection net, per node: [vx, vy, vz, fluid, gx, gy, gz, log10 ν], standardised.
struct AdvectionFeaturesOp {
  const std::uint32_t* node_particle;
  const Vec3* velocity;  // per particle (boundary particles: their own velocity)
  const ParticleKind* kind;
  Vec3 g;
  float log10_nu;
  Standardizer s;
  float* out;  // nodes × 8
  FGN_HD void operator()(std::uint32_t k) const {
    const std::uint32_t i = node_particle[k];
    const Vec3 v = velocity[i];
    const float f[8] = {v.x, v.y, v.z, kind[i] == ParticleKind::fluid ? 1.f : 0.f, g.x, g.y, g.z, log10_nu};
    for (int c = 0; c < 8; ++c) out[8 * static_cast<std::size_t>(k) + c] = s.forward(c, f[c]);
  }
};

// Collision net, per edge j → i: [x_i − x_j (3), v_i − v_j (3)], standardised.
struct CollisionFeaturesOp {
  const std::uint32_t* src;
  const std::uint32_t* dst;
  const std::uint32_t* node_particle;
  const Vec3* x;
  const Vec3* velocity;
  Standardizer s;
  float* out;  // edges × 6
  FGN_HD void operator()(std::uint32_t e) const {
    const std::uint32_t i = node_particle[dst[e]], j = node_particle[src[e]];
    const Vec3 dx = x[i] - x[j], dv = velocity[i] - velocity[j];
    const float f[6] = {dx.x, dx.y, dx.z, dv.x, dv.y, dv.z};
    for (int c = 0; c < 6; ++c) out[6 * static_cast<std::size_t>(e) + c] = s.forward(c, f[c]);
  }
};

// Pressure net, per node: [vx, vy, vz, η = n*/n0, fluid, dt ⟨∇·u⟩, Σ_j W_ij], standardised, with dt
// the model's training time step; the sixth column only where `divergence` is given (nets of the five
// features, nn::reads_divergence), the seventh only where `weight_sum` is too (nn::reads_weight_sum).
struct PressureFeaturesOp {
  const std::uint32_t* node_particle;
  const Vec3* velocity;
  const float* number_density;
  const ParticleKind* kind;
  const float* divergence;  // s⁻¹, indexed as velocity; null: five features
  float inv_n0, dt;
  Standardizer s;
  float* out;                          // nodes × 5, 6 or 7
  const float* weight_sum = nullptr;   // per node (WeightSumOp); null: not read
  FGN_HD void operator()(std::uint32_t k) const {
    const std::uint32_t i = node_particle[k];
    const Vec3 v = velocity[i];
    const float f[7] = {v.x, v.y, v.z, number_density[i] * inv_n0, kind[i] == ParticleKind::fluid ? 1.f : 0.f,
                        divergence ? dt * divergence[i] : 0.f, weight_sum ? weight_sum[k] : 0.f};
    const int cols = divergence ? (weight_sum ? 7 : 6) : 5;
    for (int c = 0; c < cols; ++c) out[cols * static_cast<std::size_t>(k) + c] = s.forward(c, f[c]);
  }
};

// Per node of a graph: Σ_j W_ij over its in-edges, the weight the kernel-weighted mean (eq. 7)
// divides out. On graph 2 it is smaller next to the free surface and the dummy layers, whose
// particles are no nodes: where the pressure equation's rows lose their neighbours to p = 0.
struct WeightSumOp {
  const std::uint32_t* offsets;
  const float* weight;
  float* out;
  FGN_HD void operator()(std::uint32_t k) const {
    float sum = 0.f;
    for (std::uint32_t e = offsets[k]; e < offsets[k + 1]; ++e) sum += weight[e];
    out[k] = sum;
  }
};

// Standardised targets: out[k][c] = s.forward(c, value[c] of node k), value = field[particle] − offset.
struct Vec3TargetOp {
  const std::uint32_t* node_particle;
  const Vec3* field;  // per particle
  Vec3 offset;        // subtracted before standardising (gravity for the advection target)
  float scale;        // then multiplied by this (1/ν for the advection target: ∇²u)
  std::uint32_t first;  // field index = node_particle[k] − first
  Standardizer s;
  float* out;
  FGN_HD void operator()(std::uint32_t k) const {
    const Vec3 v = scale * (field[node_particle[k] - first] - offset);
    out[3 * static_cast<std::size_t>(k) + 0] = s.forward(0, v.x);
    out[3 * static_cast<std::size_t>(k) + 1] = s.forward(1, v.y);
    out[3 * static_cast<std::size_t>(k) + 2] = s.forward(2, v.z);
  }
};

struct ScalarTargetOp {
  const std::uint32_t* node_particle;
  const float* field;  // per particle
  Standardizer s;
  float* out;
  FGN_HD void operator()(std::uint32_t k) const { out[k] = s.forward(0, field[node_particle[k]]); }
};

// 1 for destination rows with at least one in-edge (the collision loss only counts those).
struct HasEdgesOp {
  const std::uint32_t* offsets;
  std::uint8_t* mask;
  FGN_HD void operator()(std::uint32_t r) const { mask[r] = offsets[r + 1] > offsets[r] ? 1 : 0; }
};

}  // namespace fgn::detail::features
