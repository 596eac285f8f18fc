// Stress rollouts (fgn/stress.hpp): the checks find what they look for, and the hard cases run to a
// result (a pass or a stated failure), never to a crash.
#include <gtest/gtest.h>

#include <cmath>

#include "fgn/mps.hpp"
#include "fgn/mps_constants.hpp"
#include "fgn/stress.hpp"
#include "test_util.hpp"

namespace fgn {
namespace {

Scene tank(float fluid_top = 0.375f) {
  Scene s;
  s.name = "tank";
  s.physics.l0 = 0.05f;
  s.physics.dt = 0.002f;
  s.container.present = true;
  s.container.interior = {{0.025f, 0.025f, 0.025f}, {0.725f, 0.275f, 0.625f}};
  FluidBlock b;
  b.box = {{0.025f, 0.025f, 0.025f}, {0.275f, 0.275f, fluid_top}};
  s.fluid = {b};
  return s;
}

TEST(Stress, LoneParticleGetsTheLatticeConstantsAndFallsFreely) {
  Scene s = tank();
  s.fluid[0].box = {{0.375f, 0.125f, 0.325f}, {0.425f, 0.175f, 0.375f}};
  const HostParticles p = build_particles(s);
  ASSERT_EQ(p.counts().fluid, 1u);
  const LatticeConstants c = initial_lattice_constants(p, s.physics.l0);
  EXPECT_NEAR(c.n0, 14.418575, 1e-4);
  EXPECT_NEAR(c.n0_lap, 54.321209, 1e-4);
  Context ctx(Backend::cpu);
  MpsSolver solver(ctx, s, p);
  for (int k = 0; k < 30; ++k) solver.step();
  // Far from every wall: nothing but gravity acts on it.
  EXPECT_NEAR(solver.last_stats().max_speed, 30 * 0.002 * 9.8065, 1e-4);
}

TEST(Stress, DropSmallerThanTheKernelUsesTheLatticeConstants) {
  Scene s = tank();
  s.fluid[0].box = {{0.325f, 0.075f, 0.325f}, {0.425f, 0.175f, 0.425f}};  // 2 x 2 x 2, mid-air
  const HostParticles p = build_particles(s);
  ASSERT_EQ(p.counts().fluid, 8u);
  const LatticeConstants c = initial_lattice_constants(p, s.physics.l0);
  EXPECT_NEAR(c.n0, 14.418575, 1e-4);
  // A block against the walls has particles with full support: its own constants.
  const LatticeConstants full = initial_lattice_constants(build_particles(tank()), s.physics.l0);
  EXPECT_NEAR(full.n0, 14.418575, 1e-4);
}

TEST(Stress, RolloutOfATankPassesWithConsistentChecks) {
  Context ctx(Backend::cpu);
  const StressRun r = stress_rollout(ctx, tank(), StressSolver{}, 40, 10);
  EXPECT_TRUE(r.stable) << r.failure;
  EXPECT_EQ(r.steps_done, 40);
  ASSERT_EQ(r.checks.size(), 5u);  // steps 0, 10, 20, 30, 40
  for (std::size_t k = 0; k < r.checks.size(); ++k) EXPECT_EQ(r.checks[k].step, static_cast<std::int64_t>(10 * k));
  EXPECT_TRUE(r.count_conserved);
  EXPECT_EQ(r.max_outside, 0u);
  EXPECT_EQ(r.contained, 0u);  // nothing entered a wall, so nothing was put back
  // A collapsing column loses potential energy: it turns into motion and is dissipated, never made.
  EXPECT_LT(r.energy_growth, 0.01);
  EXPECT_EQ(r.verdict(StressBounds{}), "pass");
  EXPECT_GT(r.checks.back().max_speed, 0.1);
}

TEST(Stress, ParticlesBeyondAWallAndEnergyAreMeasured) {
  Scene s = tank();
  // Interior x in [0.025, 0.725]: within l0/2 of a face is inside, beyond is through the wall; the
  // open top never counts, a closed one does.
  const std::vector<Vec3> x = {{0.4f, 0.1f, 0.2f},  {0.74f, 0.1f, 0.2f}, {0.76f, 0.1f, 0.2f},
                               {0.4f, -0.01f, 0.2f}, {0.4f, 0.1f, -0.01f}, {0.4f, 0.1f, 5.f}};
  EXPECT_EQ(fluid_outside_container(s, Span<const Vec3>(x.data(), x.size())), 3u);
  s.container.open_top = false;
  EXPECT_EQ(fluid_outside_container(s, Span<const Vec3>(x.data(), x.size())), 4u);
  s.container.present = false;
  EXPECT_EQ(fluid_outside_container(s, Span<const Vec3>(x.data(), x.size())), 0u);
  const std::vector<Vec3> p = {{0.f, 0.f, 2.f}, {1.f, 0.f, 0.f}}, u = {{0.f, 0.f, 0.f}, {3.f, 4.f, 0.f}};
  EXPECT_DOUBLE_EQ(fluid_energy({0.f, 0.f, -10.f}, Span<const Vec3>(p.data(), 2), Span<const Vec3>(u.data(), 2)),
                   20.0 + 12.5);
}

TEST(Stress, ASplashOverAnOpenTopIsNotALeak) {
  // A 2 x 2 x 2 blob thrown up and sideways from the top of the tank's right end: it clears the walls
  // (x 0.725 … 0.925 up to z = 0.625) and falls beside the tank, inside the domain for a while.
  Scene s = tank();
  s.fluid[0].box = {{0.575f, 0.125f, 0.525f}, {0.675f, 0.225f, 0.625f}};
  VelocitySpec v;
  v.value = {0.6f, 0.f, 3.f};
  s.fluid[0].velocity = v;
  Context ctx(Backend::cpu);
  const StressRun r = stress_rollout(ctx, s, StressSolver{}, 400, 10);
  EXPECT_TRUE(r.stable) << r.failure;
  EXPECT_GT(r.max_over_top, 0u);
  EXPECT_EQ(r.max_outside, 0u);
  EXPECT_TRUE(r.count_conserved);
}

TEST(Stress, HardCasesEndInAResultNotACrash) {
  Context ctx(Backend::cpu);
  const auto cases = hard_cases(tank(), true);
  ASSERT_GE(cases.size(), 6u);
  for (const HardCase& h : cases) {
    const StressRun r = stress_rollout(ctx, h.scene, StressSolver{}, 10, 5);
    if (r.stable) {
      EXPECT_EQ(r.steps_done, 10) << h.name;
      for (const StressCheck& c : r.checks) EXPECT_TRUE(std::isfinite(c.energy)) << h.name;
    } else {
      EXPECT_FALSE(r.failure.empty()) << h.name;
    }
    if (h.name == "no_fluid") {
      EXPECT_EQ(r.fluid_initial, 0u);
    }
    if (h.name == "single_particle") {
      EXPECT_EQ(r.verdict(StressBounds{}), "pass") << r.failure;
    }
  }
}

// An obstacle's wall is entered where a path meets its shape shrunk by l0/2; a box thinner than l0
// collapses to its mid-plane, so a plate is crossed, not entered.
TEST(Stress, PathsIntoObstaclesOfEachShape) {
  const float l0 = 0.05f;
  Obstacle box;
  box.box = {{0.2f, 0.2f, 0.2f}, {0.4f, 0.4f, 0.4f}};
  const Vec3 mid{0.3f, 0.3f, 0.3f};
  EXPECT_TRUE(path_into_obstacle(box, l0, mid, mid));
  EXPECT_FALSE(path_into_obstacle(box, l0, {0.21f, 0.3f, 0.3f}, {0.21f, 0.3f, 0.3f}));  // within l0/2 of a face
  EXPECT_TRUE(path_into_obstacle(box, l0, {0.1f, 0.3f, 0.3f}, {0.5f, 0.3f, 0.3f}));     // straight through
  EXPECT_FALSE(path_into_obstacle(box, l0, {0.1f, 0.3f, 0.5f}, {0.5f, 0.3f, 0.5f}));    // above it
  EXPECT_FALSE(path_into_obstacle(box, l0, {0.1f, 0.1f, 0.1f}, {0.19f, 0.19f, 0.19f}));
  Obstacle plate = box;
  plate.box.max.x = 0.2f + l0;  // one particle thick: the core is the plane x = 0.225
  EXPECT_FALSE(path_into_obstacle(plate, l0, {0.21f, 0.3f, 0.3f}, {0.22f, 0.3f, 0.3f}));
  EXPECT_TRUE(path_into_obstacle(plate, l0, {0.21f, 0.3f, 0.3f}, {0.24f, 0.3f, 0.3f}));
  EXPECT_TRUE(path_into_obstacle(plate, l0, {0.26f, 0.3f, 0.3f}, {0.19f, 0.3f, 0.3f}));  // from the other side
  EXPECT_FALSE(path_into_obstacle(plate, l0, {0.19f, 0.3f, 0.39f}, {0.26f, 0.3f, 0.39f}));  // over its core's top
  Obstacle cyl;
  cyl.shape = Obstacle::Shape::cylinder;
  cyl.center = {0.5f, 0.5f, 0.f};
  cyl.radius = 0.1f;
  cyl.z_min = 0.f;
  cyl.z_max = 0.3f;
  EXPECT_TRUE(path_into_obstacle(cyl, l0, {0.f, 0.f, 0.f}, {0.56f, 0.5f, 0.1f}));
  EXPECT_FALSE(path_into_obstacle(cyl, l0, {0.f, 0.f, 0.f}, {0.58f, 0.5f, 0.1f}));
  EXPECT_FALSE(path_into_obstacle(cyl, l0, {0.f, 0.f, 0.f}, {0.5f, 0.5f, 0.29f}));
  Obstacle sphere;
  sphere.shape = Obstacle::Shape::sphere;
  sphere.center = {0.5f, 0.5f, 0.5f};
  sphere.radius = 0.1f;
  EXPECT_TRUE(path_into_obstacle(sphere, l0, {0.f, 0.f, 0.f}, {0.5f, 0.5f, 0.43f}));
  EXPECT_FALSE(path_into_obstacle(sphere, l0, {0.f, 0.f, 0.f}, {0.5f, 0.5f, 0.42f}));
  // Not checked: a mesh, and an obstacle that moves.
  Obstacle mesh = sphere;
  mesh.shape = Obstacle::Shape::mesh;
  EXPECT_FALSE(obstacle_checked(mesh));
  EXPECT_FALSE(path_into_obstacle(mesh, l0, mid, {0.5f, 0.5f, 0.5f}));
  Obstacle moving = box;
  moving.motion.translation = Motion::Translation::oscillation;
  EXPECT_FALSE(obstacle_checked(moving));
  EXPECT_FALSE(path_into_obstacle(moving, l0, mid, mid));
  EXPECT_TRUE(obstacle_checked(box));
}

// A lone particle thrown at a plate one particle thick: the rollout's count says whether it went
// through (it is then past the plate's mid-plane or in it) or was held (it is then in front).
TEST(Stress, AParticleThrownAtAPlateIsTracked) {
  Scene s = tank();
  s.fluid[0].box = {{0.125f, 0.125f, 0.125f}, {0.175f, 0.175f, 0.175f}};
  VelocitySpec v;
  v.value = {6.f, 0.f, 0.f};
  s.fluid[0].velocity = v;
  s.physics.gravity = {0.f, 0.f, 0.f};
  Obstacle plate;
  plate.box = {{0.4f, 0.025f, 0.025f}, {0.45f, 0.275f, 0.3f}};
  plate.wall_layers = 1;
  plate.dummy_layers = 0;
  s.obstacles = {plate};
  Context ctx(Backend::cpu);
  const StressRun r = stress_rollout(ctx, s, StressSolver{}, 40, 40);
  ASSERT_TRUE(r.stable) << r.failure;
  ASSERT_EQ(r.checks.size(), 2u);
  EXPECT_EQ(r.checks.front().into_obstacles, 0u);
  EXPECT_EQ(r.checks.back().into_obstacles, r.into_obstacles);
  MpsSolver solver(ctx, s, build_particles(s));
  for (int k = 0; k < 40; ++k) solver.step();
  const ParticleSet& ps = solver.particles();
  ASSERT_EQ(ps.fluid_count(), 1u);
  const Vec3 x = ps.position.to_host()[ps.fluid_begin()];
  if (r.into_obstacles == 0) {
    EXPECT_LT(x.x, 0.425f) << "went past the plate uncounted";
  } else {
    EXPECT_EQ(r.into_obstacles, 1u);
    EXPECT_GE(x.x, 0.425f - 1e-4f);
    EXPECT_NE(r.verdict(StressBounds{}).find("1 into an obstacle"), std::string::npos) << r.verdict(StressBounds{});
  }
}

TEST(Stress, RefusesBadArguments) {
  Context ctx(Backend::cpu);
  EXPECT_THROW(stress_rollout(ctx, tank(), StressSolver{}, 5, 0), Error);
  EXPECT_THROW(stress_rollout(ctx, tank(), StressSolver{SolverSettings::Type::fgn, nullptr, "", false}, 5, 1), Error);
}

}  // namespace
}  // namespace fgn
