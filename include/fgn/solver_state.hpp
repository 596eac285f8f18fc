// The state a solver carries from one step to the next, on the host: everything a new solver needs
// to continue a run exactly where another one stopped (MpsSolver and FgnSolver take it, and return
// it from state()). Checkpoint files (fgn/checkpoint.hpp) store it.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "fgn/mps_constants.hpp"
#include "fgn/particles.hpp"
#include "fgn/scene.hpp"

namespace fgn {

struct SolverState {
  // Every particle in the solver's row order (dummy, wall, fluid; the fluid rows as the last
  // reordering left them, which the next steps' sums depend on).
  HostParticles particles;
  std::vector<float> pressure;         // Pa, per particle (MPS: the CG's warm start)
  std::vector<float> number_density;   // per particle
  std::vector<std::uint32_t> id;       // per particle
  std::int64_t step = 0;               // steps taken (the state is at time step · dt)
  std::size_t removed = 0;             // fluid particles removed since the start
  // Of the run's initial lattice: a continued run must not recompute them from its current state.
  LatticeConstants lattice;
  Aabb domain{};                       // particles leaving it are removed
};

// Throws fgn::Error, naming `origin`, unless the arrays have one entry per particle, the particles
// are ordered dummy, wall, fluid, the step count is not negative and the lattice constants are
// positive.
void check_solver_state(const SolverState& state, const std::string& origin);

// The particle arrays of `state` in `space`.
ParticleSet particle_set_from(const SolverState& state, MemorySpace space);
// The state of a solver holding `ps` (copied to the host, synchronous) after `step` steps.
SolverState solver_state_of(const ParticleSet& ps, std::int64_t step, std::size_t removed,
                            const LatticeConstants& lattice, const Aabb& domain);

}  // namespace fgn
