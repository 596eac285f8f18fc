// n0, n0_lap and λ of an initial configuration (DESIGN.md §3).
#include "fgn/mps_constants.hpp"

#include <algorithm>
#include <cmath>

#include "fgn/context.hpp"
#include "fgn/detail/mps_kernels.hpp"
#include "fgn/error.hpp"
#include "fgn/neighbor_search.hpp"

namespace fgn {

LatticeConstants compute_lattice_constants(const HostParticles& particles, float l0, float re_n_l0, float re_lap_l0) {
  FGN_EXPECTS(l0 > 0.f && std::isfinite(l0), "compute_lattice_constants: l0 must be positive, got ", l0);
  FGN_EXPECTS(re_n_l0 > 0.f && re_lap_l0 > 0.f && std::isfinite(re_n_l0) && std::isfinite(re_lap_l0),
              "compute_lattice_constants: radii must be positive, got ", re_n_l0, " and ", re_lap_l0, " l0");
  FGN_EXPECTS(particles.is_sorted_by_kind(), "compute_lattice_constants: particles must be ordered dummy, wall, fluid");
  const ParticleCounts counts = particles.counts();
  FGN_EXPECTS(counts.fluid > 0, "compute_lattice_constants: there are no fluid particles");

  const float re_n = re_n_l0 * l0, re_lap = re_lap_l0 * l0;
  const float radius = std::max(re_n, re_lap);
  const std::size_t n = particles.size();
  const Vec3* x = particles.position.data();

  Context ctx(Backend::cpu);
  Vec3 lo, hi;
  particles.bounds(lo, hi);
  CellGrid grid(MemorySpace::host, make_grid(lo, hi, radius, std::max<std::size_t>(1024, 4 * n)));
  grid.bin_async(ctx, Span<const Vec3>(x, n), 0);

  // One search at the larger radius serves both sums. Fluid queries go in chunks so that the list of
  // a million-particle scene (≈ 120 neighbours each at 3.1 l0) stays small.
  LatticeConstants c;
  bool first = true;
  NeighborList list(MemorySpace::host);
  constexpr std::size_t chunk = std::size_t{1} << 16;
  for (std::size_t begin = counts.boundary(); begin < n; begin += chunk) {
    const std::size_t m = std::min(chunk, n - begin);
    find_neighbors(ctx, {Span<const Vec3>(x + begin, m), static_cast<std::uint32_t>(begin)}, radius, {&grid}, list);
    const auto off = list.offsets();
    const auto idx = list.indices();
    for (std::size_t q = 0; q < m; ++q) {
      double sum_n = 0.0, sum_lap = 0.0, sum_r2w = 0.0;
      for (std::uint32_t e = off[q]; e < off[q + 1]; ++e) {
        const float r2 = distance2(x[begin + q], x[idx[e]]);
        const float r = std::sqrt(r2);
        const float w_lap = mps_weight(r, re_lap);
        sum_n += mps_weight(r, re_n);
        sum_lap += w_lap;
        sum_r2w += static_cast<double>(r2) * w_lap;
      }
      c.n0 = first ? sum_n : std::max(c.n0, sum_n);
      if (first || sum_lap > c.n0_lap) {
        c.n0_lap = sum_lap;
        c.lambda = sum_lap > 0.0 ? sum_r2w / sum_lap : 0.0;
        c.reference_particle = begin + q;
      }
      first = false;
    }
  }
  return c;
}

namespace {
// The constants at the centre of a perfect cubic lattice (a 9³ block: full support at 3.1 l0).
LatticeConstants perfect_lattice_constants(float l0, float re_n_l0, float re_lap_l0) {
  HostParticles cube;
  for (int k = -4; k <= 4; ++k)
    for (int j = -4; j <= 4; ++j)
      for (int i = -4; i <= 4; ++i)
        cube.push_back({i * l0, j * l0, k * l0}, {},
                       (i == 0 && j == 0 && k == 0) ? ParticleKind::fluid : ParticleKind::wall);
  cube.sort_by_kind();
  return compute_lattice_constants(cube, l0, re_n_l0, re_lap_l0);
}
}  // namespace

LatticeConstants initial_lattice_constants(const HostParticles& particles, float l0, float re_n_l0, float re_lap_l0) {
  const LatticeConstants perfect = perfect_lattice_constants(l0, re_n_l0, re_lap_l0);
  if (particles.counts().fluid == 0) return perfect;
  LatticeConstants c = compute_lattice_constants(particles, l0, re_n_l0, re_lap_l0);
  // No fluid particle with a support as full as the lattice's (a drop smaller than the kernel, a
  // lone particle): its own sums would make the whole drop "interior" at a too low reference density,
  // or divide by zero.
  constexpr double tolerance = 1e-4;
  if (c.n0 < perfect.n0 * (1 - tolerance) || c.n0_lap < perfect.n0_lap * (1 - tolerance)) {
    const std::size_t ref = c.reference_particle;
    c = perfect;
    c.reference_particle = ref;
  }
  return c;
}

}  // namespace fgn
