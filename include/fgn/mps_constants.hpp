// Constants of the MPS discretisation taken from the initial particle configuration: the reference
// number densities n0 (at re_n) and n0_lap (at re_lap) and the Laplacian's λ (DESIGN.md §3).
#pragma once

#include <cstddef>

#include "fgn/particles.hpp"

namespace fgn {

struct LatticeConstants {
  double n0 = 0.0;      // max over fluid particles of Σ_{j≠i} w(r_ij, re_n), neighbours of every kind
  double n0_lap = 0.0;  // the same at re_lap
  double lambda = 0.0;  // m²: Σ_j r_ij² w_ij / Σ_j w_ij at re_lap, at reference_particle (textbook λ)
  std::size_t reference_particle = 0;  // index of the fluid particle attaining n0_lap (the first, on ties)
};

// Radii in units of l0 (m). The particles must be ordered dummy, wall, fluid and hold fluid; uses the
// CPU neighbour search. On a perfect cubic lattice: n0 = 14.418575, n0_lap = 54.321209,
// λ = 3.243422 l0².
LatticeConstants compute_lattice_constants(const HostParticles& particles, float l0, float re_n_l0 = 2.1f,
                                           float re_lap_l0 = 3.1f);

// The same, or those of a perfect cubic lattice when no fluid particle has as full a support as the
// lattice's (no fluid, or a fluid too small or too sparse for the kernel: a lone particle, a drop).
LatticeConstants initial_lattice_constants(const HostParticles& particles, float l0, float re_n_l0 = 2.1f,
                                           float re_lap_l0 = 3.1f);

}  // namespace fgn
