// The MPS step of DESIGN.md §3, one operation per formula. Each operation is a functor run over rows
// by detail::parallel_for — an OpenMP loop on the CPU, a CUDA kernel on the GPU — so both backends
// evaluate exactly the same expressions.
//
// Particle order (particles.hpp): dummy [0, nd), wall [nd, nb), fluid [nb, N).
// Row conventions: "fluid rows" r ↔ particle nb + r; "solver rows" r ↔ particle nd + r (every
// particle that is not dummy: the centres of the number density and of the pressure equation).
// Neighbour lists hold global particle indices and exclude the particle itself.
#pragma once

#include <cmath>
#include <cstdint>

#include "fgn/config.hpp"
#include "fgn/detail/mps_kernels.hpp"
#include "fgn/particles.hpp"
#include "fgn/vec3.hpp"

namespace fgn::detail::mps {

// Physical and method constants of one run, in SI units (radii in metres).
struct Coefficients {
  float dt = 0.f, rho = 0.f, nu = 0.f;
  Vec3 g{};
  float re_n = 0.f, re_lap = 0.f;  // number density / gradient / divergence radius; Laplacian radius
  float n0 = 0.f;                  // number density of the initial lattice at re_n
  float lap_coef = 0.f;            // 2d / (λ n0_lap), m⁻²: MPS Laplacian coefficient
  float grad_coef = 0.f;           // d / n0: gradient and divergence coefficient
  float col_dist2 = 0.f;           // (collision distance)², m²
  float col_factor = 0.f;          // (1 + e) / 2
  float beta = 0.f;                // free surface: n* < β n0
  float gamma = 0.f;               // PPE source: weight of the density term
};

}  // namespace fgn::detail::mps

namespace fgn {
struct Scene;
struct LatticeConstants;
}  // namespace fgn

namespace fgn::detail::mps {

// The coefficients of a scene's MPS operators from its settings and its initial lattice (host).
Coefficients make_coefficients(const Scene& scene, const LatticeConstants& lattice);

struct NeighborRows {
  const std::uint32_t* offsets = nullptr;
  const std::uint32_t* indices = nullptr;
};

FGN_HD FGN_FORCEINLINE float distance_of(float d2) { return std::sqrt(d2); }

// Step 1: ⟨∇²u⟩_i = 2d/(λ n0_lap) Σ_j (u_j − u_i) w(r_ij, re_lap); a_adv = ν⟨∇²u⟩ + g.
// Fluid rows, neighbours at xⁿ. Boundary particles carry their own (wall) velocity.
struct ViscosityOp {
  Coefficients c;
  const Vec3* x;
  const Vec3* u;
  NeighborRows nbr;
  std::uint32_t first;  // nb
  Vec3* accel;          // per fluid row: a_adv (the advection net's label)
  FGN_HD void operator()(std::uint32_t r) const {
    const std::uint32_t i = first + r;
    const Vec3 xi = x[i], ui = u[i];
    const float re2 = c.re_lap * c.re_lap;
    Vec3 lap{};
    for (std::uint32_t k = nbr.offsets[r]; k < nbr.offsets[r + 1]; ++k) {
      const std::uint32_t j = nbr.indices[k];
      const float d2 = distance2(x[j], xi);
      if (d2 >= re2) continue;
      lap += mps_weight(distance_of(d2), c.re_lap) * (u[j] - ui);
    }
    accel[r] = (c.nu * c.lap_coef) * lap + c.g;
  }
};

// u* = uⁿ + dt a_adv; x* = xⁿ + dt u* (semi-implicit Euler), fluid rows.
struct AdvectOp {
  float dt;
  Vec3* x;
  Vec3* u;
  const Vec3* accel;
  std::uint32_t first;
  FGN_HD void operator()(std::uint32_t r) const {
    const std::uint32_t i = first + r;
    const Vec3 v = u[i] + dt * accel[r];
    u[i] = v;
    x[i] = x[i] + dt * v;
  }
};

// Step 2: collision between particles closer than the collision distance (fluid with fluid and wall;
// dummy excluded), reference §2.4(b): for an approaching pair, f = (u_i − u_j)·r_ij > 0 with
// r_ij = x_j − x_i, Δu_i −= (1+e)/2 f/|r_ij|² r_ij. Jacobi-style: every particle reads the
// pre-collision state only, so the result does not depend on the order (DESIGN.md §5.4).
// Walls are partners of equal mass at their own velocity and are not moved. Fluid rows, at x*.
struct CollisionOp {
  Coefficients c;
  const Vec3* x;
  const Vec3* u;
  const ParticleKind* kind;
  NeighborRows nbr;
  std::uint32_t first;       // nb
  std::uint32_t row_offset;  // fluid row r is row row_offset + r of nbr
  Vec3* dv;  // per fluid row: Δv (the collision net's label)
  FGN_HD void operator()(std::uint32_t r) const {
    const std::uint32_t i = first + r;
    const std::uint32_t row = row_offset + r;
    const Vec3 xi = x[i], ui = u[i];
    Vec3 d{};
    for (std::uint32_t k = nbr.offsets[row]; k < nbr.offsets[row + 1]; ++k) {
      const std::uint32_t j = nbr.indices[k];
      if (kind[j] == ParticleKind::dummy) continue;
      const Vec3 rij = x[j] - xi;
      const float d2 = norm2(rij);
      if (d2 >= c.col_dist2 || d2 <= 0.f) continue;
      const float f = dot(ui - u[j], rij);
      if (f > 0.f) d -= (c.col_factor * f / d2) * rij;
    }
    dv[r] = d;
  }
};

// u** = u* + Δv; x** = x* + Δv dt, fluid rows.
struct ApplyCollisionOp {
  float dt;
  Vec3* x;
  Vec3* u;
  const Vec3* dv;
  std::uint32_t first;
  FGN_HD void operator()(std::uint32_t r) const {
    const std::uint32_t i = first + r;
    const Vec3 d = dv[r];
    u[i] += d;
    x[i] += dt * d;
  }
};

// Step 3 and the divergence of step 4, solver rows at x**:
//   n*_i = Σ_j w(r_ij, re_n) (all kinds); free surface where n*_i < β n0;
//   ⟨∇·u⟩_i = d/n0 Σ_j (u_j − u_i)·(x_j − x_i) w(r_ij, re_n) / r_ij².
struct DensityDivergenceOp {
  Coefficients c;
  const Vec3* x;
  const Vec3* u;
  NeighborRows nbr;
  std::uint32_t first;      // nd
  float* number_density;    // per particle
  float* divergence;        // per solver row, s⁻¹
  std::uint8_t* unknown;    // per solver row: 1 = pressure unknown, 0 = free surface (p = 0)
  FGN_HD void operator()(std::uint32_t r) const {
    const std::uint32_t i = first + r;
    const Vec3 xi = x[i], ui = u[i];
    const float re2 = c.re_n * c.re_n;
    float n = 0.f, div = 0.f;
    for (std::uint32_t k = nbr.offsets[r]; k < nbr.offsets[r + 1]; ++k) {
      const std::uint32_t j = nbr.indices[k];
      const Vec3 d = x[j] - xi;
      const float d2 = norm2(d);
      if (d2 >= re2 || d2 <= 0.f) continue;
      const float w = mps_weight(distance_of(d2), c.re_n);
      n += w;
      div += dot(u[j] - ui, d) * w / d2;
    }
    number_density[i] = n;
    divergence[r] = c.grad_coef * div;
    unknown[r] = n >= c.beta * c.n0 ? 1 : 0;
  }
};

// Step 4: one row of the pressure Poisson equation, A p = b with
//   A_ii = c Σ_j w_ij (every neighbour within re_lap: dummy and free-surface ones act as p = 0),
//   A_ij = −c w_ij for pressure unknowns j,
//   b_i = γ (ρ0/dt²)(n*_i − n0)/n0 − (1−γ)(ρ0/dt)⟨∇·u*⟩_i,
// i.e. −⟨∇²p⟩_i = −[(1−γ)(ρ0/dt)⟨∇·u*⟩_i − γ(ρ0/dt²)(n*_i − n0)/n0]. A is symmetric and diagonally
// dominant. Off-diagonal entries are stored as +c w_ij (the SpMV subtracts them) in the row's slots of
// the neighbour list (compressed rows with gaps: row r starts at offsets[r] and has row_len[r]
// entries). Rows that are not unknowns become identity rows with b = 0, so the system size is the
// fixed number of solver rows and no host read is needed to set it up.
struct AssembleOp {
  Coefficients c;
  const Vec3* x;
  const ParticleKind* kind;
  const float* number_density;
  const float* divergence;
  const std::uint8_t* unknown;
  NeighborRows nbr;
  std::uint32_t first;  // nd
  std::uint32_t* cols;  // solver-row index of the neighbour
  float* vals;          // c w_ij
  std::uint32_t* row_len;
  double* diag;
  double* b;

  // Rows that are not unknowns: identity, b = 0.
  FGN_HD void identity_row(std::uint32_t r) const {
    row_len[r] = 0;
    diag[r] = 1.0;
    b[r] = 0.0;
  }
  // Neighbour entry k of row r: returns its weight w(r_ij, re_lap) (0 beyond re_lap) and whether it
  // is an off-diagonal entry (j an unknown), with its column.
  FGN_HD float entry(std::uint32_t r, std::uint32_t k, bool& off_diagonal, std::uint32_t& col) const {
    const std::uint32_t j = nbr.indices[k];
    const float d2 = distance2(x[j], x[first + r]);
    off_diagonal = false;
    if (d2 >= c.re_lap * c.re_lap) return 0.f;
    const float w = mps_weight(distance_of(d2), c.re_lap);
    off_diagonal = w > 0.f && j >= first && kind[j] != ParticleKind::dummy && unknown[j - first];
    col = j - first;
    return w;
  }
  FGN_HD void finish_row(std::uint32_t r, float sum_w, std::uint32_t len) const {
    const std::uint32_t i = first + r;
    row_len[r] = len;
    diag[r] = static_cast<double>(c.lap_coef) * sum_w;
    const double rho = c.rho, dt = c.dt;
    b[r] = c.gamma * (rho / (dt * dt)) * (static_cast<double>(number_density[i]) - c.n0) / c.n0 -
           (1.0 - c.gamma) * (rho / dt) * static_cast<double>(divergence[r]);
  }
  // The row in entry order (CPU; the GPU runs the same entries a warp at a time, keeping this order).
  FGN_HD void operator()(std::uint32_t r) const {
    if (!unknown[r]) {
      identity_row(r);
      return;
    }
    const std::uint32_t off = nbr.offsets[r];
    float sum_w = 0.f;
    std::uint32_t len = 0;
    for (std::uint32_t k = off; k < nbr.offsets[r + 1]; ++k) {
      bool keep;
      std::uint32_t col = 0;
      const float w = entry(r, k, keep, col);
      sum_w += w;
      if (keep) {
        cols[off + len] = col;
        vals[off + len] = c.lap_coef * w;
        ++len;
      }
    }
    finish_row(r, sum_w, len);
  }
};

// Step 5a: p_i = max(p_i, 0) on unknowns, 0 on free-surface rows (dummy pressures stay 0).
struct ScatterPressureOp {
  const double* solution;
  const std::uint8_t* unknown;
  std::uint32_t first;  // nd
  float* pressure;      // per particle
  FGN_HD void operator()(std::uint32_t r) const {
    const double p = unknown[r] ? solution[r] : 0.0;
    pressure[first + r] = p > 0.0 ? static_cast<float>(p) : 0.f;
  }
};

// Step 5b: ⟨∇p⟩_i = d/n0 Σ_j (p_j − p̂_i)(x_j − x_i) w(r_ij, re_n)/r_ij², p̂_i the minimum over the
// neighbourhood including i; a_i = −⟨∇p⟩_i/ρ0. Fluid rows at x**.
struct PressureGradientOp {
  Coefficients c;
  const Vec3* x;
  const float* pressure;
  NeighborRows nbr;
  std::uint32_t first;  // nb
  std::uint32_t row_offset;  // fluid row r is row row_offset + r of nbr (nb − nd for solver-row lists)
  Vec3* accel;          // per fluid row
  FGN_HD void operator()(std::uint32_t r) const {
    const std::uint32_t i = first + r;
    const std::uint32_t row = row_offset + r;
    const Vec3 xi = x[i];
    const float re2 = c.re_n * c.re_n;
    float p_min = pressure[i];
    for (std::uint32_t k = nbr.offsets[row]; k < nbr.offsets[row + 1]; ++k) {
      const std::uint32_t j = nbr.indices[k];
      if (distance2(x[j], xi) < re2) p_min = fminf(p_min, pressure[j]);
    }
    Vec3 grad{};
    for (std::uint32_t k = nbr.offsets[row]; k < nbr.offsets[row + 1]; ++k) {
      const std::uint32_t j = nbr.indices[k];
      const Vec3 d = x[j] - xi;
      const float d2 = norm2(d);
      if (d2 >= re2 || d2 <= 0.f) continue;
      const float w = mps_weight(distance_of(d2), c.re_n);
      grad += ((pressure[j] - p_min) * w / d2) * d;
    }
    accel[r] = (-c.grad_coef / c.rho) * grad;
  }
};

// uⁿ⁺¹ = u** + dt a; xⁿ⁺¹ = x** + dt (uⁿ⁺¹ − u**) = x** + dt² a, fluid rows.
struct ApplyPressureOp {
  float dt;
  Vec3* x;
  Vec3* u;
  const Vec3* accel;
  std::uint32_t first;
  FGN_HD void operator()(std::uint32_t r) const {
    const std::uint32_t i = first + r;
    const Vec3 a = accel[r];
    u[i] += dt * a;
    x[i] += (dt * dt) * a;
  }
};

// Initial guess of the pressure solve: the previous step's pressure (warm start) or zero.
struct InitialGuessOp {
  const float* pressure;
  const std::uint8_t* unknown;
  std::uint32_t first;  // nd
  bool warm;
  double* x;
  FGN_HD void operator()(std::uint32_t r) const { x[r] = (warm && unknown[r]) ? pressure[first + r] : 0.0; }
};

}  // namespace fgn::detail::mps
