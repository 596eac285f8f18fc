// Metrics of DESIGN.md §6 (paper §4.2): the asymmetric Chamfer distance (eq. 28), the velocity
// divergence (eq. 29) and density deviation (eq. 30) of a fluid state, and the relative residual of a
// pressure field in the MPS pressure equation (eq. 32). All run on the CPU (post-processing), except
// PressureEquationBuffers, the same equation in a context's memory for the pressure net's training.
//
// Divergence and number density use the MPS operators of the solvers (detail/mps_ops.hpp,
// DensityDivergenceOp) at re_n with wall and dummy particles as neighbours:
//   ⟨∇·u⟩_i = (d / n0) Σ_j (u_j − u_i)·(x_j − x_i) w(r_ij) / r_ij²,
//   Δη_i = (η_i − η*) / η*,  η* = n0, the maximum number density of the initial frame.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "fgn/context.hpp"
#include "fgn/mps_constants.hpp"
#include "fgn/particles.hpp"
#include "fgn/scene.hpp"
#include "fgn/span.hpp"
#include "fgn/vec3.hpp"

namespace fgn {

// Mean over `from` of the distance to the closest point of `to` (eq. 28), m. Exact (a grid search
// with a growing shell); 0 when `from` is empty, +inf when `to` is empty.
double chamfer_distance(Span<const Vec3> from, Span<const Vec3> to);

// The solver's number density and velocity divergence at a state `all` (ordered dummy, wall, fluid)
// on the CPU: detail::mps::DensityDivergenceOp at re_n with every particle as a neighbour, for the
// rows r = 0, 1, … of particles first + r.
struct DensityDivergence {
  std::vector<float> number_density;  // per particle (0 before `first`)
  std::vector<float> divergence;      // per row, s⁻¹
  std::vector<std::uint8_t> unknown;  // per row: n ≥ β n0 (a pressure unknown, not free surface)
};
DensityDivergence density_divergence(const Scene& scene, const LatticeConstants& lattice, const HostParticles& all,
                                     std::uint32_t first);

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

// The MPS pressure equation A p = b of one state (DESIGN.md §3, the rows of detail::mps::AssembleOp),
// in host memory over the solver rows: row r is particle first + r (every particle that is not dummy).
// Only the rows that are pressure unknowns (unknown[r] != 0) take part: the equation is A_UU p_U = b_U
// over the unknowns U; the other rows are the solver's identity rows (p = 0, the free surface) and are
// left out of every product and norm below. Row r's off-diagonal entries are the row_len[r] entries
// from offsets[r] (compressed rows with gaps, as the solver stores them): column cols[k] (always an
// unknown) with A_{r,cols[k]} = −vals[k]; A_rr = diag[r]. A_UU is symmetric, bit for bit (both rows
// evaluate A_ij = −c w(|x_i − x_j|) at the same distance); the products below do not rely on it.
struct PressureEquation {
  std::uint32_t first = 0;  // number of dummy particles: solver row r is particle first + r
  std::vector<std::uint32_t> offsets, row_len, cols;
  std::vector<float> vals;
  std::vector<double> diag, b;
  std::vector<std::uint8_t> unknown;

  std::size_t rows() const { return diag.size(); }
  std::size_t unknowns() const;
  double rhs_norm() const;  // ‖b‖₂ over the unknowns
  // y = A x on the unknown rows, y = 0 on the others; x per solver row, read on the unknowns only.
  void multiply(const double* x, double* y) const;
  // y = Aᵀ x with x read on the unknown rows (y is 0 off the unknowns).
  void multiply_transpose(const double* x, double* y) const;
  // R(x) = ‖A x − b‖² / ‖b‖² (x per solver row, read on the unknowns only; 0 when b = 0), and where
  // `grad` is given (one per solver row) its gradient dR/dx = 2 Aᵀ(A x − b) / ‖b‖² (0 off the unknowns).
  double relative_residual_squared(const double* x, double* grad = nullptr) const;
  // The residual of a pressure field `p` (one value per particle; dummy and non-unknown entries ignored).
  PressureResidual residual(Span<const float> p) const;
};

// The MPS pressure equation of one state in the memory of a context (either backend), in
// PressureEquation's layout, and the pressure net's residual loss term on it
// (TrainSettings::residual_weight in training.hpp; the formulas in detail/pressure_residual_ops.hpp):
// a training step on the GPU assembles and evaluates it there, and its outputs and their gradient
// stay on the device.
class PressureEquationBuffers {
 public:
  explicit PressureEquationBuffers(Context& ctx);
  ~PressureEquationBuffers();
  PressureEquationBuffers(PressureEquationBuffers&&) noexcept;
  PressureEquationBuffers& operator=(PressureEquationBuffers&&) noexcept;

  // Assembles the equation at the state (x**, u**) of `particles` (on the host, ordered dummy, wall,
  // fluid) with the solver's operators on the neighbours within re_lap: number density, divergence
  // and unknowns (DensityDivergenceOp), then the rows (AssembleOp).
  void assemble(const Scene& scene, const LatticeConstants& lattice, const HostParticles& particles);
  std::size_t rows() const;
  std::uint32_t first() const;  // solver row r is particle first + r (the dummies come before)
  // ⟨∇·u⟩ of each solver row (s⁻¹; DensityDivergenceOp at re_n), in the context's memory.
  const float* divergence() const;
  // A copy in host memory.
  PressureEquation to_host() const;

  // From standardised network outputs `out` (one per node; node k is particle node_particle[k]),
  // p̂ = out · out_std + out_mean on the unknown rows (0 on unknowns without a node): returns
  // R = ‖A p̂ − b‖²/‖b‖² (0 when b = 0) and, where `dout` is given, adds α dR/dout to it. node_particle,
  // out and dout are in the context's memory. Synchronises.
  double residual_term(Span<const std::uint32_t> node_particle, const float* out, float out_mean, float out_std,
                       double alpha, float* dout);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Assembles the MPS pressure equation at the state (x**, u**) of `particles` (ordered dummy, wall,
// fluid) with the solver's operators (number density, divergence, unknowns, AssembleOp), on the CPU:
// PressureEquationBuffers' assembly, in host memory.
PressureEquation assemble_pressure_equation(const Scene& scene, const LatticeConstants& lattice,
                                            const HostParticles& particles);

// The residual of the pressure field `p` (one value per particle; dummy entries ignored) in the MPS
// pressure equation assembled at the state of `particles`: assemble_pressure_equation(...).residual(p).
PressureResidual pressure_equation_residual(const Scene& scene, const LatticeConstants& lattice,
                                            const HostParticles& particles, Span<const float> p);

}  // namespace fgn
