// MPS solver: physical properties (a tank at rest stays at rest with hydrostatic pressure), the pressure
// solve meets its tolerance, the collision is order independent, failures stop the run with the last
// good state, particles leaving the domain are removed and counted, a particle pushed into a
// container wall is put back and counted, and CPU and CUDA agree.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <cstdio>
#include <limits>
#include <numeric>

#include "fgn/context.hpp"
#include "fgn/detail/particle_ops.hpp"
#include "fgn/mps.hpp"
#include "fgn/scene.hpp"
#include "test_util.hpp"

namespace fgn {
namespace {

// A tank 0.5 × 0.25 m with water 0.5 m deep (10 × 5 × 10 particles at l0 = 0.05).
const char* hydrostatic_json = R"({
  "name": "test_hydrostatic",
  "container": {"min": [0.025, 0.025, 0.025], "max": [0.525, 0.275, 0.825]},
  "fluid": [{"shape": "box", "min": [0.025, 0.025, 0.025], "max": [0.525, 0.275, 0.525]}],
  "run": {"steps": 1000}
})";

// A small dam break: a 6 × 4 × 8 column in a 1.0 × 0.2 m tank.
const char* dam_json = R"({
  "name": "test_dam",
  "container": {"min": [0.025, 0.025, 0.025], "max": [1.025, 0.225, 0.625]},
  "fluid": [{"shape": "box", "min": [0.025, 0.025, 0.025], "max": [0.325, 0.225, 0.425]}],
  "run": {"steps": 100}
})";

Scene scene_from(const char* json) { return parse_scene(json, "test scene"); }

struct MpsRun {
  Context ctx;
  Scene scene;
  HostParticles initial;
  MpsSolver solver;
  MpsRun(Backend b, const Scene& s) : ctx(b), scene(s), initial(build_particles(s)), solver(ctx, scene, initial) {}
};

// Fluid state on the host, ordered by particle id (the solver reorders particles by cell).
struct FluidById {
  std::vector<Vec3> x, u;
  std::vector<float> p;
};
FluidById fluid_by_id(const ParticleSet& ps) {
  const auto x = ps.position.to_host(), u = ps.velocity.to_host();
  const auto p = ps.pressure.to_host();
  const auto id = ps.id.to_host();
  const std::size_t first = ps.fluid_begin(), nf = ps.fluid_count();
  std::vector<std::size_t> order(nf);
  std::iota(order.begin(), order.end(), std::size_t{0});
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return id[first + a] < id[first + b]; });
  FluidById f;
  for (std::size_t k : order) {
    f.x.push_back(x[first + k]);
    f.u.push_back(u[first + k]);
    f.p.push_back(p[first + k]);
  }
  return f;
}

TEST(Mps, LatticeConstantsOfTheInitialState) {
  MpsRun run(Backend::cpu, scene_from(dam_json));
  const auto& lc = run.solver.lattice();
  EXPECT_NEAR(lc.n0, 14.418575, 1e-3);
  EXPECT_NEAR(lc.n0_lap, 54.321209, 1e-3);
  EXPECT_NEAR(lc.lambda / (0.05 * 0.05), 3.2434, 2e-3);
}

TEST(Mps, TankAtRestStaysAtRestWithHydrostaticPressure) {
  MpsRun run(Backend::cpu, scene_from(hydrostatic_json));
  const double g = 9.8065, rho = 1000.0, l0 = 0.05;
  const FluidById f0 = fluid_by_id(ParticleSet(run.initial, MemorySpace::host));
  auto centre_z = [](const FluidById& f) {
    double z = 0;
    for (const Vec3& x : f.x) z += x.z;
    return z / static_cast<double>(f.x.size());
  };
  float max_speed = 0.f;
  double max_rms = 0, max_density_dev = 0;
  for (int s = 0; s < 1000; ++s) {  // 2 s of simulated time
    run.solver.step();
    max_speed = std::max(max_speed, run.solver.last_stats().max_speed);
    if (s % 50 == 49) {
      const FluidById f = fluid_by_id(run.solver.particles());
      double e = 0;
      for (const Vec3& u : f.u) e += norm2(u);
      max_rms = std::max(max_rms, std::sqrt(e / static_cast<double>(f.u.size())));
      const auto n = run.solver.particles().number_density.to_host();
      const double n0 = run.solver.lattice().n0;
      double dev = 0;
      for (std::size_t i = run.solver.particles().fluid_begin(); i < n.size(); ++i)
        dev += std::abs(n[i] / n0 - 1.0);
      max_density_dev = std::max(max_density_dev, dev / static_cast<double>(run.solver.particles().fluid_count()));
    }
  }
  const FluidById f = fluid_by_id(run.solver.particles());
  // MPS on a cubic lattice develops particle-scale noise (the inviscid fluid keeps what the settling
  // of the lattice releases); the water as a whole stays at rest: its centre of mass sinks by less
  // than a fifth of a spacing (the density term holds the pressure with ~2% compression) and the
  // noise stays a few percent of sqrt(g h) = 2.2 m/s.
  EXPECT_LT(std::abs(centre_z(f) - centre_z(f0)), 0.2 * l0);
  EXPECT_LT(max_rms, 0.15) << "RMS particle speed, m/s";
  EXPECT_LT(max_speed, 0.6f) << "largest particle speed, m/s";
  EXPECT_LT(max_density_dev, 0.03) << "mean |n/n0 − 1| of the fluid";
  // Bottom pressure: the lowest layer (centres at z = 0.05 m, 0.475 m below the water's top face).
  double sum = 0;
  int count = 0;
  for (std::size_t i = 0; i < f.x.size(); ++i)
    if (f.x[i].z < 0.075f) {
      sum += f.p[i];
      ++count;
    }
  ASSERT_GT(count, 0);
  const double expected = rho * g * 0.475;
  EXPECT_NEAR(sum / count, expected, 0.1 * expected);
  std::printf("hydrostatic tank, 2 s: bottom pressure %.0f Pa (rho g h = %.0f), max RMS speed %.3f m/s, max speed %.3f m/s, mean |n/n0-1| %.4f\n",
              sum / count, expected, max_rms, max_speed, max_density_dev);
}

TEST(Mps, PressureSolveMeetsItsTolerance) {
  Scene s = scene_from(dam_json);
  s.solver.mps.cg_tolerance = 1e-6;
  s.solver.mps.cg_max_iterations = 1000;
  MpsRun run(Backend::cpu, s);
  for (int i = 0; i < 30; ++i) {
    run.solver.step();
    const auto& st = run.solver.last_stats();
    EXPECT_TRUE(st.cg_converged) << "step " << st.step;
    EXPECT_LE(st.cg_relative_residual, 1.5e-6) << "step " << st.step;
    EXPECT_GT(st.unknowns, 0u);
  }
}

TEST(Mps, CollisionIsSymmetricAndOrderIndependent) {
  // Two fluid particles 0.8 l0 apart approaching each other, far from a resting 5×5×5 block that sets
  // n0 (so the pair is free surface, p = 0, and only the collision acts on it).
  auto make = [](bool swapped) {
    HostParticles p;
    const Vec3 a{1.0f, 0.0f, 0.0f}, b{1.04f, 0.0f, 0.0f};
    const Vec3 ua{1.0f, 0.0f, 0.0f}, ub{-1.0f, 0.0f, 0.0f};
    if (!swapped) {
      p.push_back(a, ua, ParticleKind::fluid);
      p.push_back(b, ub, ParticleKind::fluid);
    } else {
      p.push_back(b, ub, ParticleKind::fluid);
      p.push_back(a, ua, ParticleKind::fluid);
    }
    for (int k = 0; k < 5; ++k)
      for (int j = 0; j < 5; ++j)
        for (int i = 0; i < 5; ++i) p.push_back({i * 0.05f, j * 0.05f, k * 0.05f}, {}, ParticleKind::fluid);
    return p;
  };
  Scene s;
  s.physics.gravity = {0, 0, 0};
  s.domain = Aabb{{-1, -1, -1}, {2, 1, 1}};
  for (bool swapped : {false, true}) {
    Context ctx(Backend::cpu);
    HostParticles p = make(swapped);
    MpsSolver solver(ctx, s, p);
    solver.step();
    const auto u = solver.particles().velocity.to_host();
    const auto id = solver.particles().id.to_host();
    Vec3 ua{}, ub{};
    for (std::size_t k = 0; k < id.size(); ++k) {
      if (id[k] == 0) (swapped ? ub : ua) = u[k];
      if (id[k] == 1) (swapped ? ua : ub) = u[k];
    }
    // e = 0.2: the approach speed 2 m/s becomes a separation speed 0.4 m/s, momentum conserved.
    EXPECT_NEAR(ua.x, -0.2f, 1e-5f);
    EXPECT_NEAR(ub.x, 0.2f, 1e-5f);
    EXPECT_NEAR(ua.x + ub.x, 0.f, 1e-6f);
    EXPECT_EQ(ua.y, 0.f);
  }
}

TEST(Mps, RunawayStopsWithTheLastGoodState) {
  Scene s = scene_from(dam_json);
  s.solver.max_speed = 0.05f;  // the falling column passes this within a few steps
  MpsRun run(Backend::cpu, s);
  std::vector<Vec3> before;
  std::int64_t failed_at = -1;
  for (int i = 0; i < 50 && failed_at < 0; ++i) {
    before = run.solver.particles().position.to_host();
    try {
      run.solver.step();
    } catch (const SimulationError& e) {
      failed_at = e.step();
      EXPECT_NE(std::string(e.what()).find("max_speed"), std::string::npos) << e.what();
    }
  }
  ASSERT_GT(failed_at, 0);
  EXPECT_EQ(run.solver.steps_taken(), failed_at - 1);
  EXPECT_EQ(run.solver.particles().position.to_host(), before);
}

TEST(Mps, NonFiniteStateStopsTheRun) {
  Scene s = scene_from(dam_json);
  s.physics.gravity = {0, 0, std::numeric_limits<float>::quiet_NaN()};
  MpsRun run(Backend::cpu, s);
  bool threw = false;
  for (int i = 0; i < 5 && !threw; ++i) {
    try {
      run.solver.step();
    } catch (const SimulationError& e) {
      threw = true;
      EXPECT_NE(std::string(e.what()).find("non-finite"), std::string::npos) << e.what();
    }
  }
  EXPECT_TRUE(threw);
}

TEST(Mps, ParticlesLeavingTheDomainAreRemovedAndCounted) {
  // A block falling freely out of a small domain (no container).
  Scene s = parse_scene(R"({
    "fluid": [{"shape": "box", "min": [0.0, 0.0, 0.0], "max": [0.2, 0.2, 0.2]}],
    "domain": {"min": [-0.5, -0.5, -0.1], "max": [0.5, 0.5, 0.5]}
  })",
                        "free fall");
  MpsRun run(Backend::cpu, s);
  const std::size_t n0 = run.solver.particles().fluid_count();
  ASSERT_GT(n0, 0u);
  for (int i = 0; i < 120; ++i) run.solver.step();  // 0.24 s: falls ~0.28 m, below z = -0.1
  const auto& st = run.solver.last_stats();
  EXPECT_EQ(st.removed + run.solver.particles().fluid_count(), n0);
  EXPECT_GT(st.removed, 0u);
}

// The walls' keeping, particle by particle: an interior [0, 1]³ with l0 = 0.05 (margin l0/2, the
// wall and dummy layers 4.5 l0 deep).
TEST(Mps, ContainOpPutsParticlesInsideAWallBackOnItsFace) {
  const float nan = std::numeric_limits<float>::quiet_NaN();
  struct Case {
    const char* what;
    bool open_top;
    Vec3 x, u;
    bool moved;
    Vec3 x_after, u_after;
  };
  const std::vector<Case> cases{
      {"inside", true, {0.5f, 0.5f, 0.5f}, {-1, 0, 0}, false, {0.5f, 0.5f, 0.5f}, {-1, 0, 0}},
      {"within the margin", true, {-0.02f, 0.5f, 0.5f}, {-1, 0, 0}, false, {-0.02f, 0.5f, 0.5f}, {-1, 0, 0}},
      {"in the -x wall, moving out", true, {-0.06f, 0.5f, 0.5f}, {-2, 1, 3}, true, {0, 0.5f, 0.5f}, {0, 1, 3}},
      {"in the +x wall, moving in", true, {1.06f, 0.5f, 0.5f}, {-2, 0, 0}, true, {1, 0.5f, 0.5f}, {-2, 0, 0}},
      {"in a corner of the floor", true, {-0.1f, 1.1f, -0.03f}, {-1, 1, -1}, true, {0, 1, 0}, {0, 0, 0}},
      {"beyond the layers", true, {-0.3f, 0.5f, 0.5f}, {-1, 0, 0}, false, {-0.3f, 0.5f, 0.5f}, {-1, 0, 0}},
      {"above an open top, over a side wall", true, {1.1f, 0.5f, 1.05f}, {1, 0, 0}, false, {1.1f, 0.5f, 1.05f}, {1, 0, 0}},
      {"in a lid", false, {0.5f, 0.5f, 1.1f}, {0, 0, 2}, true, {0.5f, 0.5f, 1}, {0, 0, 0}},
      {"above an open top", true, {0.5f, 0.5f, 1.1f}, {0, 0, 2}, false, {0.5f, 0.5f, 1.1f}, {0, 0, 2}},
      {"not finite", true, {nan, 0.5f, 0.5f}, {0, 0, 0}, false, {nan, 0.5f, 0.5f}, {0, 0, 0}},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.what);
    Vec3 x = c.x, u = c.u;
    const detail::ContainOp op{{0, 0, 0}, {1, 1, 1}, 0.025f, 0.225f, c.open_top, &x, &u, 0};
    EXPECT_EQ(op(0), c.moved ? 1u : 0u);
    for (int a = 0; a < 3; ++a) {
      const float* xa = &x.x;
      const float* xe = &c.x_after.x;
      const float* ua = &u.x;
      const float* ue = &c.u_after.x;
      if (std::isnan(xe[a])) {
        EXPECT_TRUE(std::isnan(xa[a]));
      } else {
        EXPECT_EQ(xa[a], xe[a]) << "axis " << a;
      }
      EXPECT_EQ(ua[a], ue[a]) << "axis " << a;
    }
  }
}

// A fluid particle placed inside the tank's -x wall, between its two wall layers and moving out, is
// put back on the wall's face by the next step and counted; the others are not touched by it.
void expect_particle_in_wall_put_back(Backend backend) {
  const Scene s = scene_from(dam_json);
  const float l0 = s.physics.l0, face = s.container.interior.min.x;
  HostParticles p = build_particles(s);
  std::size_t k = p.size();
  for (std::size_t i = 0; i < p.size(); ++i)
    if (p.kind[i] == ParticleKind::fluid && p.position[i].x < face + l0) {  // a particle next to the -x wall
      k = i;
      break;
    }
  ASSERT_LT(k, p.size());
  p.position[k].x = face - l0;  // between the first and the second wall layer
  p.velocity[k] = {-0.5f, 0.f, 0.f};
  Context ctx(backend);
  MpsSolver solver(ctx, s, p);
  solver.step();
  EXPECT_EQ(solver.last_stats().contained, 1u);
  const ParticleSet& ps = solver.particles();
  const auto x = ps.position.to_host(), u = ps.velocity.to_host();
  const auto id = ps.id.to_host();
  bool found = false;
  for (std::size_t i = ps.fluid_begin(); i < ps.size(); ++i) {
    EXPECT_GE(x[i].x, face - 0.5f * l0) << "fluid particle " << id[i] << " is inside the -x wall";
    if (id[i] != static_cast<std::uint32_t>(k)) continue;
    found = true;
    EXPECT_EQ(x[i].x, face);
    EXPECT_GE(u[i].x, 0.f);
  }
  EXPECT_TRUE(found);
  for (int i = 0; i < 20; ++i) solver.step();  // back among the fluid, it stays out of the wall
  EXPECT_EQ(solver.last_stats().contained, 0u);
}

TEST(Mps, ParticleInsideAWallIsPutBackAndCounted) { expect_particle_in_wall_put_back(Backend::cpu); }

TEST(MpsCuda, ParticleInsideAWallIsPutBackAndCounted) {
  FGN_REQUIRE_CUDA();
  expect_particle_in_wall_put_back(Backend::cuda);
}

// ---- CUDA against CPU -----------------------------------------------------------------------------

void expect_agreement(const FluidById& cpu, const FluidById& gpu, double pos_tol, double p_tol) {
  ASSERT_EQ(cpu.x.size(), gpu.x.size());
  double max_dx = 0, p_num = 0, p_den = 0;
  for (std::size_t i = 0; i < cpu.x.size(); ++i) {
    max_dx = std::max(max_dx, static_cast<double>(norm(cpu.x[i] - gpu.x[i])));
    p_num += (cpu.p[i] - gpu.p[i]) * static_cast<double>(cpu.p[i] - gpu.p[i]);
    p_den += cpu.p[i] * static_cast<double>(cpu.p[i]);
  }
  EXPECT_LE(max_dx, pos_tol);
  EXPECT_LE(std::sqrt(p_num / std::max(p_den, 1e-30)), p_tol);
}

TEST(MpsCuda, OneStepAgreesWithCpu) {
  FGN_REQUIRE_CUDA();
  Scene s = scene_from(dam_json);
  s.solver.mps.cg_tolerance = 1e-8;
  s.solver.mps.cg_max_iterations = 1000;
  MpsRun cpu(Backend::cpu, s), gpu(Backend::cuda, s);
  cpu.solver.step();
  gpu.solver.step();
  // DESIGN: positions within 1e-5 l0, pressure within 1e-3 (relative, RMS).
  expect_agreement(fluid_by_id(cpu.solver.particles()), fluid_by_id(gpu.solver.particles()), 1e-5 * 0.05, 1e-3);
}

TEST(MpsCuda, HundredStepsAgreeWithCpuInTheStatistics) {
  FGN_REQUIRE_CUDA();
  Scene s = scene_from(dam_json);
  MpsRun cpu(Backend::cpu, s), gpu(Backend::cuda, s);
  for (int i = 0; i < 100; ++i) {
    cpu.solver.step();
    gpu.solver.step();
  }
  const FluidById c = fluid_by_id(cpu.solver.particles()), g = fluid_by_id(gpu.solver.particles());
  ASSERT_EQ(c.x.size(), g.x.size());
  // The flow is chaotic in the detail; compare what a user measures: the front, the centre of mass,
  // the mean pressure, the mean speed.
  auto stats = [](const FluidById& f) {
    double front = 0, zc = 0, pm = 0, sp = 0;
    for (std::size_t i = 0; i < f.x.size(); ++i) {
      front = std::max(front, static_cast<double>(f.x[i].x));
      zc += f.x[i].z;
      pm += f.p[i];
      sp += norm(f.u[i]);
    }
    const double n = static_cast<double>(f.x.size());
    return std::array<double, 4>{front, zc / n, pm / n, sp / n};
  };
  const auto sc = stats(c), sg = stats(g);
  EXPECT_NEAR(sg[0], sc[0], 0.2 * 0.05) << "front position";
  EXPECT_NEAR(sg[1], sc[1], 0.02 * sc[1]) << "centre of mass height";
  EXPECT_NEAR(sg[2], sc[2], 0.02 * sc[2]) << "mean pressure";
  EXPECT_NEAR(sg[3], sc[3], 0.02 * sc[3]) << "mean speed";
}

}  // namespace
}  // namespace fgn
