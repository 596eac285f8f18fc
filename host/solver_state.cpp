#include "fgn/solver_state.hpp"

#include <cmath>

#include "fgn/error.hpp"

namespace fgn {

void check_solver_state(const SolverState& s, const std::string& origin) {
  const std::size_t n = s.particles.size();
  FGN_EXPECTS(s.particles.velocity.size() == n && s.particles.kind.size() == n && s.pressure.size() == n &&
                  s.number_density.size() == n && s.id.size() == n,
              origin, ": particle arrays differ in length (position ", n, ", velocity ", s.particles.velocity.size(),
              ", kind ", s.particles.kind.size(), ", pressure ", s.pressure.size(), ", number_density ",
              s.number_density.size(), ", id ", s.id.size(), ")");
  for (std::size_t i = 0; i < n; ++i)
    FGN_EXPECTS(is_valid_kind(static_cast<std::uint8_t>(s.particles.kind[i])), origin, ": particle ", i,
                " has kind ", static_cast<int>(s.particles.kind[i]), " (1 fluid, 2 wall, 3 dummy)");
  FGN_EXPECTS(s.particles.is_sorted_by_kind(), origin, ": particles are not ordered dummy, wall, fluid");
  FGN_EXPECTS(s.step >= 0, origin, ": negative step count ", s.step);
  FGN_EXPECTS(s.lattice.n0 > 0 && s.lattice.n0_lap > 0 && s.lattice.lambda > 0 && std::isfinite(s.lattice.n0) &&
                  std::isfinite(s.lattice.n0_lap) && std::isfinite(s.lattice.lambda),
              origin, ": lattice constants must be positive (n0 ", s.lattice.n0, ", n0_lap ", s.lattice.n0_lap,
              ", lambda ", s.lattice.lambda, ")");
}

ParticleSet particle_set_from(const SolverState& s, MemorySpace space) {
  ParticleSet ps(s.particles, space);
  const std::size_t n = s.particles.size();
  ps.pressure.copy_from_host(s.pressure.data(), n);
  ps.number_density.copy_from_host(s.number_density.data(), n);
  ps.id.copy_from_host(s.id.data(), n);
  return ps;
}

SolverState solver_state_of(const ParticleSet& ps, std::int64_t step, std::size_t removed,
                            const LatticeConstants& lattice, const Aabb& domain) {
  SolverState s;
  s.particles = ps.to_host();
  s.pressure = ps.pressure.to_host();
  s.number_density = ps.number_density.to_host();
  s.id = ps.id.to_host();
  s.step = step;
  s.removed = removed;
  s.lattice = lattice;
  s.domain = domain;
  return s;
}

}  // namespace fgn
