// Metrics of DESIGN.md §6 (paper §4.2): the asymmetric Chamfer distance (eq. 28), the velocity
// divergence (eq. 29) and density deviation (eq. 30) of a fluid state, and the relative residual of a
// pressure field in the MPS pressure equation (eq. 32). All run on the CPU (post-processing).
//
// Divergence and number density use the MPS operators of the solvers (detail/mps_ops.hpp,
// DensityDivergenceOp) at re_n with wall and dummy particles as neighbours:
//   ⟨∇·u⟩_i = (d / n0) Σ_j (u_j − u_i)·(x_j − x_i) w(r_ij) / r_ij²,
//   Δη_i = (η_i − η*) / η*,  η* = n0, the maximum number density of the initial frame.
#pragma once

#include <cstddef>
#include <string>
#include <vector>

#include "fgn/mps_constants.hpp"
#include "fgn/particles.hpp"
#include "fgn/scene.hpp"
#include "fgn/span.hpp"
#include "fgn/vec3.hpp"

namespace fgn {

// Mean over `from` of the distance to the closest point of `to` (eq. 28), m. Exact (a grid search
// with a growing shell); 0 when `from` is empty, +inf when `to` is empty.
double chamfer_distance(Span<const Vec3> from, Span<const Vec3> to);

struct FieldMetrics {
  std::size_t fluid = 0;
  double density_deviation_mean = 0, density_deviation_max = 0;  // |Δη_i| over fluid particles
  double interior_density_deviation_mean = 0;                     // the same, particles with η_i ≥ β η*
  double divergence_mean = 0, divergence_max = 0;                 // |⟨∇·u⟩_i|, s⁻¹
};

// The metrics of one state: `boundary` holds the wall and dummy particles (fluid ignored), `x`, `u`
// the fluid particles. `scene` supplies re_n and β, `lattice` η* = n0.
FieldMetrics field_metrics(const Scene& scene, const LatticeConstants& lattice, const HostParticles& boundary,
                           Span<const Vec3> x, Span<const Vec3> u);

struct PressureResidual {
  double residual = 0;   // ‖A p − b‖₂ over the pressure unknowns
  double rhs = 0;        // ‖b‖₂
  std::size_t unknowns = 0;
  double relative() const { return rhs > 0 ? residual / rhs : 0.0; }
};

// The MPS pressure equation A p = b (DESIGN.md §3, the rows of detail::mps::AssembleOp) assembled at
// the state (x**, u**) of `particles` (ordered dummy, wall, fluid) and the residual of the pressure
// field `p` (one value per particle; dummy entries ignored) in it.
PressureResidual pressure_equation_residual(const Scene& scene, const LatticeConstants& lattice,
                                            const HostParticles& particles, Span<const float> p);

}  // namespace fgn
