// Metrics of DESIGN.md §6 (include/fgn/evaluation.hpp), on the CPU.
#include "fgn/evaluation.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>

#include "fgn/context.hpp"
#include "fgn/detail/conjugate_gradient.hpp"
#include "fgn/detail/mps_ops.hpp"
#include "fgn/detail/parallel.hpp"
#include "fgn/error.hpp"
#include "fgn/neighbor_search.hpp"

namespace fgn {

namespace {

// A uniform grid of points for nearest-point queries (cells sorted by a counting sort).
class NearestGrid {
 public:
  explicit NearestGrid(Span<const Vec3> pts) : pts_(pts) {
    lo_ = hi_ = pts.size() ? pts[0] : Vec3{};
    for (const Vec3& p : pts) {
      lo_ = {std::min(lo_.x, p.x), std::min(lo_.y, p.y), std::min(lo_.z, p.z)};
      hi_ = {std::max(hi_.x, p.x), std::max(hi_.y, p.y), std::max(hi_.z, p.z)};
    }
    // About two points per cell.
    const double vol = std::max(1e-30, static_cast<double>(hi_.x - lo_.x) * (hi_.y - lo_.y) * (hi_.z - lo_.z));
    const double ext = std::max({hi_.x - lo_.x, hi_.y - lo_.y, hi_.z - lo_.z, 1e-6f});
    h_ = static_cast<float>(std::max(std::cbrt(2.0 * vol / std::max<std::size_t>(1, pts.size())), ext / 256.0));
    for (int a = 0; a < 3; ++a) {
      const float e = a == 0 ? hi_.x - lo_.x : a == 1 ? hi_.y - lo_.y : hi_.z - lo_.z;
      dim_[a] = std::max(1, static_cast<int>(e / h_) + 1);
    }
    const std::size_t cells = static_cast<std::size_t>(dim_[0]) * dim_[1] * dim_[2];
    start_.assign(cells + 1, 0);
    std::vector<std::size_t> cell(pts.size());
    for (std::size_t i = 0; i < pts.size(); ++i) {
      cell[i] = index(coord(pts[i]));
      ++start_[cell[i] + 1];
    }
    for (std::size_t c = 0; c < cells; ++c) start_[c + 1] += start_[c];
    order_.resize(pts.size());
    std::vector<std::size_t> fill(start_.begin(), start_.end() - 1);
    for (std::size_t i = 0; i < pts.size(); ++i) order_[fill[cell[i]]++] = static_cast<std::uint32_t>(i);
  }

  // Distance from q to the closest point (+inf when there are none).
  double nearest(const Vec3& q) const {
    if (pts_.size() == 0) return std::numeric_limits<double>::infinity();
    const auto c = coord(q);
    double best2 = std::numeric_limits<double>::infinity();
    const int rmax = std::max({dim_[0], dim_[1], dim_[2]});
    for (int r = 0; r <= rmax; ++r) {
      for (int dz = -r; dz <= r; ++dz) {
        for (int dy = -r; dy <= r; ++dy) {
          for (int dx = -r; dx <= r; ++dx) {
            if (std::max({std::abs(dx), std::abs(dy), std::abs(dz)}) != r) continue;  // the shell only
            const int x = c[0] + dx, y = c[1] + dy, z = c[2] + dz;
            if (x < 0 || y < 0 || z < 0 || x >= dim_[0] || y >= dim_[1] || z >= dim_[2]) continue;
            const std::size_t cell = index({x, y, z});
            for (std::size_t k = start_[cell]; k < start_[cell + 1]; ++k) {
              const Vec3 d = pts_[order_[k]] - q;
              best2 = std::min(best2, static_cast<double>(d.x) * d.x + static_cast<double>(d.y) * d.y +
                                          static_cast<double>(d.z) * d.z);
            }
          }
        }
      }
      // Every point beyond shell r is at least r·h away from q (q lies in its clamped cell or
      // outside the grid on that cell's side).
      const double bound = static_cast<double>(r) * h_;
      if (best2 <= bound * bound) break;
    }
    return std::sqrt(best2);
  }

 private:
  std::array<int, 3> coord(const Vec3& p) const {
    auto cl = [](float v, int n) { return std::min(n - 1, std::max(0, static_cast<int>(std::floor(v)))); };
    return {cl((p.x - lo_.x) / h_, dim_[0]), cl((p.y - lo_.y) / h_, dim_[1]), cl((p.z - lo_.z) / h_, dim_[2])};
  }
  std::size_t index(const std::array<int, 3>& c) const {
    return (static_cast<std::size_t>(c[2]) * dim_[1] + c[1]) * dim_[0] + c[0];
  }
  Span<const Vec3> pts_;
  Vec3 lo_{}, hi_{};
  float h_ = 1.f;
  std::array<int, 3> dim_{1, 1, 1};
  std::vector<std::size_t> start_;
  std::vector<std::uint32_t> order_;
};

// Neighbour rows of the particles [first, n) among all particles, within `radius`.
NeighborList rows_of(Context& ctx, const HostParticles& all, std::uint32_t first, float radius) {
  Vec3 lo, hi;
  all.bounds(lo, hi);
  CellGrid grid(MemorySpace::host, make_grid(lo, hi, radius));
  const Span<const Vec3> pts(all.position.data(), all.size());
  grid.bin_async(ctx, pts, 0);
  NeighborList list(MemorySpace::host);
  find_neighbors(ctx, {Span<const Vec3>(all.position.data() + first, all.size() - first), first}, radius, {&grid},
                 list);
  return list;
}

}  // namespace

double chamfer_distance(Span<const Vec3> from, Span<const Vec3> to) {
  if (from.size() == 0) return 0.0;
  const NearestGrid grid(to);
  double sum = 0;
#pragma omp parallel for schedule(dynamic, 256) reduction(+ : sum)
  for (std::int64_t i = 0; i < static_cast<std::int64_t>(from.size()); ++i) sum += grid.nearest(from[i]);
  return sum / static_cast<double>(from.size());
}

FieldMetrics field_metrics(const Scene& scene, const LatticeConstants& lattice, const HostParticles& boundary,
                           Span<const Vec3> x, Span<const Vec3> u) {
  FieldMetrics m;
  m.fluid = x.size();
  if (x.size() == 0) return m;
  const HostParticles all = with_fluid(boundary, x, u);
  const auto nb = static_cast<std::uint32_t>(all.size() - x.size());
  const detail::mps::Coefficients c = detail::mps::make_coefficients(scene, lattice);
  Context ctx(Backend::cpu);
  const NeighborList list = rows_of(ctx, all, nb, c.re_n);
  std::vector<float> n(all.size(), 0.f), div(x.size(), 0.f);
  std::vector<std::uint8_t> interior(x.size(), 0);
  detail::parallel_for_cpu(x.size(), detail::mps::DensityDivergenceOp{c, all.position.data(), all.velocity.data(),
                                                                       {list.offsets().data(), list.indices().data()},
                                                                       nb, n.data(), div.data(), interior.data()});
  const double eta = lattice.n0;
  double dd = 0, di = 0, dv = 0;
  std::size_t ni = 0;
  for (std::size_t k = 0; k < x.size(); ++k) {
    const double d = std::abs(static_cast<double>(n[nb + k]) - eta) / eta;
    dd += d;
    m.density_deviation_max = std::max(m.density_deviation_max, d);
    if (interior[k]) {
      di += d;
      ++ni;
    }
    const double a = std::abs(static_cast<double>(div[k]));
    dv += a;
    m.divergence_max = std::max(m.divergence_max, a);
  }
  const auto nf = static_cast<double>(x.size());
  m.density_deviation_mean = dd / nf;
  m.interior_density_deviation_mean = ni ? di / static_cast<double>(ni) : 0.0;
  m.divergence_mean = dv / nf;
  return m;
}

PressureResidual pressure_equation_residual(const Scene& scene, const LatticeConstants& lattice,
                                            const HostParticles& particles, Span<const float> p) {
  FGN_EXPECTS(particles.is_sorted_by_kind(), "pressure_equation_residual: particles must be ordered dummy, wall, fluid");
  FGN_EXPECTS(p.size() == particles.size(), "pressure_equation_residual: ", p.size(), " pressures for ",
              particles.size(), " particles");
  const ParticleCounts counts = particles.counts();
  const auto nd = static_cast<std::uint32_t>(counts.dummy);
  const auto rows = static_cast<std::uint32_t>(particles.size() - nd);
  PressureResidual res;
  if (rows == 0) return res;
  const detail::mps::Coefficients c = detail::mps::make_coefficients(scene, lattice);
  Context ctx(Backend::cpu);
  const NeighborList list = rows_of(ctx, particles, nd, c.re_lap);
  const detail::mps::NeighborRows nbr{list.offsets().data(), list.indices().data()};
  std::vector<float> n(particles.size(), 0.f), div(rows, 0.f), vals(std::max<std::size_t>(1, list.num_entries()));
  std::vector<std::uint8_t> unknown(rows, 0);
  std::vector<std::uint32_t> cols(vals.size()), row_len(rows);
  std::vector<double> diag(rows), b(rows), x(rows);
  const Vec3* pos = particles.position.data();
  detail::parallel_for_cpu(rows, detail::mps::DensityDivergenceOp{c, pos, particles.velocity.data(), nbr, nd, n.data(),
                                                                  div.data(), unknown.data()});
  detail::parallel_for_cpu(rows, detail::mps::AssembleOp{c, pos, particles.kind.data(), n.data(), div.data(),
                                                         unknown.data(), nbr, nd, cols.data(), vals.data(),
                                                         row_len.data(), diag.data(), b.data()});
  for (std::uint32_t r = 0; r < rows; ++r) x[r] = unknown[r] ? static_cast<double>(p[nd + r]) : 0.0;
  const detail::SparseRowsView a{rows, nbr.offsets, row_len.data(), cols.data(), vals.data(), diag.data()};
  double rr = 0, bb = 0;
  for (std::uint32_t r = 0; r < rows; ++r) {
    if (!unknown[r]) continue;
    const double e = detail::spmv_row(a, r, x.data()) - b[r];
    rr += e * e;
    bb += b[r] * b[r];
    ++res.unknowns;
  }
  res.residual = std::sqrt(rr);
  res.rhs = std::sqrt(bb);
  return res;
}

}  // namespace fgn
