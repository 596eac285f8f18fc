// Metrics of DESIGN.md §6: the grid Chamfer distance against brute force, the density deviation and
// divergence of known fields, and the pressure-equation residual of the MPS solver's own pressure.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "fgn/evaluation.hpp"
#include "fgn/mps.hpp"
#include "fgn/scene.hpp"
#include "test_util.hpp"

namespace fgn {
namespace {

double brute_chamfer(const std::vector<Vec3>& a, const std::vector<Vec3>& b) {
  double s = 0;
  for (const Vec3& p : a) {
    double best = std::numeric_limits<double>::infinity();
    for (const Vec3& q : b) best = std::min(best, static_cast<double>(norm(p - q)));
    s += best;
  }
  return s / static_cast<double>(a.size());
}

TEST(Evaluation, ChamferMatchesBruteForce) {
  // Clustered and spread sets, queries inside and far outside the target's box.
  const auto a = test::random_points(700, {-1, -1, -1}, {2, 2, 2}, 3);
  auto b = test::random_points(500, {0, 0, 0}, {1, 0.2f, 1}, 4);
  b.push_back({5, 5, 5});
  const double grid = chamfer_distance({a.data(), a.size()}, {b.data(), b.size()});
  EXPECT_NEAR(grid, brute_chamfer(a, b), 1e-6 * brute_chamfer(a, b));
  const double back = chamfer_distance({b.data(), b.size()}, {a.data(), a.size()});
  EXPECT_NEAR(back, brute_chamfer(b, a), 1e-6 * brute_chamfer(b, a));
  EXPECT_DOUBLE_EQ(chamfer_distance({a.data(), a.size()}, {a.data(), a.size()}), 0.0);
  const std::vector<Vec3> one{{0.5f, 0.1f, 0.5f}};
  EXPECT_NEAR(chamfer_distance({a.data(), a.size()}, {one.data(), 1}), brute_chamfer(a, one), 1e-6);
}

TEST(Evaluation, FieldMetricsOfRestAndRigidMotion) {
  // The initial dam-break block: interior particles sit at η* (deviation 0), a uniform velocity has
  // no divergence; a uniform expansion u = k x has divergence 3k in the interior.
  const Scene scene = load_scene(test::source_path("scenes/dam_collapse_4k.json"));
  const HostParticles init = build_particles(scene);
  const LatticeConstants lat = initial_lattice_constants(init, scene.physics.l0);
  std::vector<Vec3> x, u, expand;
  HostParticles boundary;
  for (std::size_t i = 0; i < init.size(); ++i) {
    if (init.kind[i] == ParticleKind::fluid) {
      x.push_back(init.position[i]);
      u.push_back({});
      expand.push_back(0.5f * init.position[i]);
    } else {
      boundary.push_back(init.position[i], {}, init.kind[i]);
    }
  }
  const FieldMetrics m = field_metrics(scene, lat, boundary, {x.data(), x.size()}, {u.data(), u.size()});
  EXPECT_EQ(m.fluid, x.size());
  EXPECT_LT(m.interior_density_deviation_mean, 1e-3);
  EXPECT_GT(m.density_deviation_max, 0.1);  // the free surface is below η*
  EXPECT_EQ(m.divergence_max, 0.0);
  const FieldMetrics e = field_metrics(scene, lat, boundary, {x.data(), x.size()}, {expand.data(), expand.size()});
  EXPECT_GT(e.divergence_max, 1.2);  // 3k = 1.5 1/s in the interior (the walls do not move)
  EXPECT_GT(e.divergence_mean, 0.3);
}

TEST(Evaluation, MpsPressureSolvesItsOwnEquation) {
  // After a step the solver's pressure solution satisfies its own pressure equation to the CG
  // tolerance; p = 0 leaves the whole right-hand side.
  Scene scene = load_scene(test::source_path("scenes/dam_collapse_4k.json"));
  scene.solver.mps.cg_tolerance = 1e-6;
  const HostParticles init = build_particles(scene);
  Context ctx(Backend::cpu);
  MpsSolver solver(ctx, scene, init);
  struct Capture : MpsObserver {
    HostParticles state;
    std::vector<float> p;
    void on_advection(std::int64_t, const ParticleSet&, Span<const Vec3>) override {}
    void on_collision(std::int64_t, const ParticleSet&, Span<const Vec3>) override {}
    std::vector<double> raw;
    void on_pressure(std::int64_t, const ParticleSet& ps, Span<const double> solution) override {
      raw.assign(solution.begin(), solution.end());
      const auto x = ps.position.to_host(), v = ps.velocity.to_host();
      const auto k = ps.kind.to_host();
      state = HostParticles{};
      for (std::size_t i = 0; i < x.size(); ++i) state.push_back(x[i], v[i], k[i]);
      p = ps.pressure.to_host();
    }
  } cap;
  solver.set_observer(&cap);
  for (int s = 0; s < 20; ++s) solver.step();
  // The unclamped solution (the pressure net's label) solves the equation to the CG tolerance.
  const std::size_t nd = init.counts().dummy;
  ASSERT_EQ(cap.raw.size(), cap.p.size() - nd);
  std::vector<float> raw(nd, 0.f);
  for (double v : cap.raw) raw.push_back(static_cast<float>(v));
  const PressureResidual r = pressure_equation_residual(scene, solver.lattice(), cap.state, {raw.data(), raw.size()});
  EXPECT_EQ(r.unknowns, solver.last_stats().unknowns);
  EXPECT_GT(r.unknowns, 3000u);
  EXPECT_GT(r.rhs, 0.0);
  EXPECT_LT(r.relative(), 1e-4);
  // The clamped pressure the solver moves particles with does not.
  const PressureResidual c = pressure_equation_residual(scene, solver.lattice(), cap.state, {cap.p.data(), cap.p.size()});
  EXPECT_GT(c.relative(), 10 * r.relative());
  const std::vector<float> zero(cap.p.size(), 0.f);
  const PressureResidual z = pressure_equation_residual(scene, solver.lattice(), cap.state, {zero.data(), zero.size()});
  EXPECT_NEAR(z.relative(), 1.0, 1e-9);
  EXPECT_EQ(z.unknowns, r.unknowns);
}

}  // namespace
}  // namespace fgn
