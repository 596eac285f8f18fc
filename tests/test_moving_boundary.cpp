// Moving boundaries: the motion formulas against finite differences and by hand, the swept bounds
// against sampling, scene keys and errors, which particles belong to which body, and runs: Galilean
// invariance of MPS (a tank moving at constant velocity is the resting tank carried along), a
// container that carries its water to a new place, a paddle that stirs the fluid the way it turns,
// FGN with a moving container, a resumed run identical to an uninterrupted one, and the CUDA path
// against the CPU path.
#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <vector>

#include "fgn/context.hpp"
#include "fgn/error.hpp"
#include "fgn/fgn_solver.hpp"
#include "fgn/motion.hpp"
#include "fgn/mps.hpp"
#include "fgn/nn/model.hpp"
#include "fgn/scene.hpp"
#include "test_fgn_util.hpp"
#include "test_util.hpp"

namespace fgn {
namespace {

double distance(Vec3 a, Vec3 b) { return static_cast<double>(norm(a - b)); }

Motion path_motion() {
  Motion m;
  m.translation = Motion::Translation::path;
  m.path = {{0.0, 0, 0, 0}, {0.5, 0.2, 0, 0}, {1.0, 0.2, -0.4, 0.1}};
  return m;
}

TEST(Motion, PathInterpolatesAndHolds) {
  const Motion m = path_motion();
  RigidPose p = motion_pose(m, 0.25);
  EXPECT_NEAR(p.offset.x, 0.1, 1e-7);
  EXPECT_NEAR(p.velocity.x, 0.4, 1e-7);
  p = motion_pose(m, 0.5);  // a keyframe: the next segment's slope
  EXPECT_NEAR(p.offset.x, 0.2, 1e-7);
  EXPECT_NEAR(p.velocity.x, 0.0, 1e-7);
  EXPECT_NEAR(p.velocity.y, -0.8, 1e-6);
  EXPECT_NEAR(p.velocity.z, 0.2, 1e-6);
  p = motion_pose(m, 3.0);  // after the last keyframe: there, at rest
  EXPECT_NEAR(p.offset.y, -0.4, 1e-7);
  EXPECT_NEAR(p.offset.z, 0.1, 1e-7);
  EXPECT_EQ(norm(p.velocity), 0.f);
  // No rotation: the pivot is zero, so a translated particle is p0 + d with one rounding.
  EXPECT_EQ(p.pivot, (Vec3{}));
  const Vec3 p0{0.123f, 4.56f, -7.89f};
  EXPECT_EQ(p.place(p0), p0 + p.offset);
}

// Velocities are the time derivatives of the placed positions (central differences off the kinks).
TEST(Motion, VelocityIsTheDerivativeOfThePlacement) {
  Motion m;
  m.translation = Motion::Translation::oscillation;
  m.amplitude = {0.05, -0.02, 0.01};
  m.period = 0.8;
  m.rotation = Motion::Rotation::oscillation;
  m.axis = {0.0, 0.6, 0.8};
  m.pivot = {0.3, 0.2, 0.1};
  m.amplitude_deg = 25;
  m.rotation_period = 1.1;
  m.start = 0.1;
  m.end = 2.0;
  const Vec3 p0{0.7f, -0.1f, 0.4f};
  const double h = 1e-3;
  for (double t : {0.3, 0.77, 1.5}) {
    const RigidPose p = motion_pose(m, t), a = motion_pose(m, t - h), b = motion_pose(m, t + h);
    const Vec3 x = p.place(p0);
    const Vec3 fd = (1.f / static_cast<float>(2 * h)) * (b.place(p0) - a.place(p0));
    EXPECT_LT(distance(p.velocity_at(x), fd), 2e-3 * (1 + norm(fd))) << "t = " << t;
    // Rigid: distances to the pivot's current place are kept.
    EXPECT_NEAR(norm(x - (p.pivot + p.offset)), norm(p0 - p.pivot), 1e-5);
    EXPECT_LT(distance(p.to_body(x), p0), 1e-6);  // the inverse
  }
  // Before start at rest where built; after end held, at rest.
  EXPECT_LT(distance(motion_pose(m, 0.05).place(p0), p0), 1e-6);
  EXPECT_EQ(norm(motion_pose(m, 0.05).velocity_at(p0)), 0.f);
  const RigidPose late = motion_pose(m, 3.0), at_end = motion_pose(m, 2.0);
  EXPECT_LT(distance(late.place(p0), at_end.place(p0)), 1e-6);
  EXPECT_EQ(norm(late.velocity_at(late.place(p0))), 0.f);
}

TEST(Motion, SteadyRotationByHand) {
  Motion m;
  m.rotation = Motion::Rotation::steady;
  m.axis = {0, 0, 1};
  m.pivot = {1, 1, 0};
  m.angular_velocity = 3.14159265358979 / 2;  // a quarter turn per second
  const RigidPose p = motion_pose(m, 1.0);
  const Vec3 x = p.place({2.f, 1.f, 0.5f});  // (1, 0) from the pivot → (0, 1)
  EXPECT_NEAR(x.x, 1.0, 1e-6);
  EXPECT_NEAR(x.y, 2.0, 1e-6);
  EXPECT_NEAR(x.z, 0.5, 1e-6);
  const Vec3 v = p.velocity_at(x);  // ω × r = (π/2) ẑ × ŷ = −(π/2) x̂
  EXPECT_NEAR(v.x, -3.14159265 / 2, 1e-6);
  EXPECT_NEAR(v.y, 0.0, 1e-6);
}

// Every corner of the box at every sampled time lies within the swept bounds.
TEST(Motion, SweptBoundsHoldEverySampledPose) {
  std::vector<Motion> motions{path_motion()};
  Motion osc;
  osc.translation = Motion::Translation::oscillation;
  osc.amplitude = {0.1, 0, -0.05};
  osc.period = 0.3;
  osc.rotation = Motion::Rotation::steady;
  osc.axis = {0.267261, 0.534522, 0.801784};
  osc.pivot = {0.5, 0.5, 0.5};
  osc.angular_velocity = 2.0;
  motions.push_back(osc);
  for (const Motion& m : motions) {
    const Vec3 lo0{0.f, 0.2f, 0.1f}, hi0{1.f, 0.6f, 0.3f};
    Vec3 lo = lo0, hi = hi0;
    swept_bounds(m, lo, hi);
    for (int s = 0; s <= 400; ++s) {
      const RigidPose p = motion_pose(m, 2.0 * s / 400);
      for (int c = 0; c < 8; ++c) {
        const Vec3 q = p.place({(c & 1) ? hi0.x : lo0.x, (c & 2) ? hi0.y : lo0.y, (c & 4) ? hi0.z : lo0.z});
        EXPECT_TRUE(q.x >= lo.x - 1e-5f && q.y >= lo.y - 1e-5f && q.z >= lo.z - 1e-5f && q.x <= hi.x + 1e-5f &&
                    q.y <= hi.y + 1e-5f && q.z <= hi.z + 1e-5f);
      }
    }
  }
}

std::string scene_error(const std::string& motion) {
  try {
    (void)parse_scene(R"({"container": {"min": [0, 0, 0], "max": [1, 1, 1], "motion": )" + motion + "}}", "m.json");
  } catch (const Error& e) {
    return e.what();
  }
  return "accepted";
}

TEST(Motion, SceneKeysAndErrors) {
  const Scene s = parse_scene(R"({
    "container": {"min": [0.025, 0.025, 0.025], "max": [1.025, 1.025, 1.025],
                  "motion": {"oscillation": {"amplitude": [0.1, 0, 0], "period": 2}, "start": 0.5, "end": 4.5}},
    "obstacles": [{"shape": "box", "min": [0.425, 0.425, 0.025], "max": [0.625, 0.625, 0.425],
                   "motion": {"rotation": {"axis": [0, 0, 2], "pivot": [0.525, 0.525, 0], "amplitude_deg": 30, "period": 1}}},
                  {"shape": "sphere", "center": [0.2, 0.2, 0.8], "radius": 0.1}]
  })",
                                "m.json");
  EXPECT_EQ(s.container.motion.translation, Motion::Translation::oscillation);
  EXPECT_DOUBLE_EQ(s.container.motion.start, 0.5);
  EXPECT_DOUBLE_EQ(s.container.motion.end, 4.5);
  EXPECT_EQ(s.obstacles[0].motion.rotation, Motion::Rotation::oscillation);
  EXPECT_DOUBLE_EQ(s.obstacles[0].motion.axis[2], 1.0);  // normalised
  EXPECT_FALSE(s.obstacles[1].motion.moves());
  EXPECT_EQ(moving_bodies(s).size(), 2u);
  EXPECT_TRUE(has_moving_boundaries(s));

  const auto has = [](const std::string& what, const std::string& part) { return what.find(part) != std::string::npos; };
  EXPECT_TRUE(has(scene_error(R"({"path": [[0, 0.1, 0, 0], [1, 0, 0, 0]]})"),
                  "container.motion.path[0]: the first keyframe's offset must be [0, 0, 0]"));
  EXPECT_TRUE(has(scene_error(R"({"path": [[0, 0, 0, 0], [1, 0, 0, 0], [1, 1, 0, 0]]})"),
                  "container.motion.path[2]: keyframe times must increase"));
  EXPECT_TRUE(has(scene_error(R"({"path": [[0, 0, 0, 0]]})"), "container.motion.path: expected at least two keyframes"));
  EXPECT_TRUE(has(scene_error(R"({"path": [[0, 0, 0, 0], [1, 0, 0, 0]], "oscillation": {"amplitude": [1, 0, 0], "period": 1}})"),
                  "container.motion.oscillation: give either path or oscillation"));
  EXPECT_TRUE(has(scene_error(R"({"path": [[0, 0, 0, 0], [1, 0, 0, 0]], "start": 1})"),
                  "container.motion.start: applies to an oscillation or a rotation"));
  EXPECT_TRUE(has(scene_error(R"({"rotation": {"axis": [0, 0, 1], "pivot": [0, 0, 0]}})"),
                  "container.motion.rotation: give either angular_velocity"));
  EXPECT_TRUE(has(scene_error(R"({"rotation": {"axis": [0, 0, 0], "pivot": [0, 0, 0], "angular_velocity": 1}})"),
                  "container.motion.rotation.axis: must not be zero"));
  EXPECT_TRUE(has(scene_error(R"({"oscillation": {"amplitude": [1, 0, 0], "period": 0}})"),
                  "container.motion.oscillation.period"));
  EXPECT_TRUE(has(scene_error(R"({"oscillation": {"amplitude": [1, 0, 0], "period": 1}, "start": 2, "end": 1})"),
                  "container.motion.end: must be later than start"));
  EXPECT_TRUE(has(scene_error(R"({"spin": 1})"), "container.motion.spin: unknown key"));
  EXPECT_TRUE(has(scene_error(R"({})"), "container.motion: give a path, an oscillation or a rotation"));
}

TEST(Motion, BodiesOfTheBoundaryParticles) {
  const Scene s = parse_scene(R"({
    "container": {"min": [0.025, 0.025, 0.025], "max": [1.025, 0.525, 0.525]},
    "obstacles": [{"shape": "box", "min": [0.225, 0.125, 0.025], "max": [0.325, 0.225, 0.225]},
                  {"shape": "sphere", "center": [0.7, 0.25, 0.3], "radius": 0.1,
                   "motion": {"path": [[0, 0, 0, 0], [1, 0.1, 0, 0]]}}],
    "fluid": [{"min": [0.425, 0.025, 0.025], "max": [0.575, 0.525, 0.125]}]
  })",
                                "b.json");
  const HostParticles all = build_particles(s);
  const BoundaryBodies b = build_boundary_bodies(s);
  ASSERT_EQ(b.position.size(), all.counts().boundary());
  std::size_t moving = 0;
  for (std::size_t i = 0; i < b.position.size(); ++i) {
    EXPECT_EQ(b.position[i], all.position[i]);
    if (b.body[i] == 0) continue;
    EXPECT_EQ(b.body[i], 1);  // the only moving body: the sphere
    EXPECT_LT(distance(b.position[i], {0.7f, 0.25f, 0.3f}), 0.1);
    ++moving;
  }
  EXPECT_GT(moving, 0u);
  // The sphere's particles are exactly the points of the static scene's sphere.
  Scene still = s;
  still.obstacles[1].motion = Motion{};
  const HostParticles st = build_particles(still);
  EXPECT_EQ(st.position, all.position);
  // The domain holds the sphere's whole path.
  const Aabb d = scene_domain(s, all), ds = scene_domain(still, st);
  EXPECT_EQ(d.min, ds.min);
  EXPECT_GE(d.max.x, 0.7f + 0.1f + 0.1f);
}

// A tank (4 x 4 x 3 of water) and, for the moving case, the same carried at v along x.
std::string tank_json(float v, float seconds) {
  const std::string motion = v == 0.f ? ""
                                      : R"(, "motion": {"path": [[0, 0, 0, 0], [)" + std::to_string(seconds) + ", " +
                                            std::to_string(v * seconds) + ", 0, 0]]}";
  return R"({"physics": {"l0": 0.05, "dt": 0.002},
    "container": {"min": [0.025, 0.025, 0.025], "max": [0.225, 0.225, 0.325])" +
         motion + R"(},
    "fluid": [{"min": [0.025, 0.025, 0.025], "max": [0.225, 0.225, 0.175]}],
    "initial_velocity": {"type": "constant", "value": [)" +
         std::to_string(v) + R"(, 0, 0]}})";
}

// MPS only sees velocity differences and advects everything alike, so a tank moving at constant
// velocity V is the resting tank carried along: x(t) = x_rest(t) + V t, u(t) = u_rest(t) + V.
TEST(MovingBoundary, MpsIsGalileanInvariant) {
  const float v = 0.5f;
  const int steps = 100;
  const Scene rest = parse_scene(tank_json(0.f, 1.f), "rest.json"), moving = parse_scene(tank_json(v, 1.f), "moving.json");
  Context ctx(Backend::cpu);
  const HostParticles start = build_particles(rest);
  MpsSolver a(ctx, rest, start), b(ctx, moving, build_particles(moving));
  for (int i = 0; i < steps; ++i) {
    a.step();
    b.step();
  }
  const HostParticles ha = a.particles().to_host(), hb = b.particles().to_host();
  ASSERT_EQ(ha.size(), hb.size());
  // Fluid rows are reordered by cell, and the shifted tank bins differently: match them by id.
  const auto by_id = [](const ParticleSet& ps, const HostParticles& h) {
    std::vector<std::uint32_t> id(h.size());
    ps.id.copy_to_host(id.data());
    std::vector<std::size_t> row(h.size());
    for (std::size_t i = 0; i < h.size(); ++i) row[id[i]] = i;
    return row;
  };
  const std::vector<std::size_t> ra = by_id(a.particles(), ha), rb = by_id(b.particles(), hb);
  const Vec3 shift{v * steps * 0.002f, 0.f, 0.f};
  double worst_x = 0, worst_u = 0, moved = 0;
  for (std::size_t k = 0; k < ha.size(); ++k) {
    const std::size_t i = ra[k], j = rb[k];
    worst_x = std::max(worst_x, distance(hb.position[j], ha.position[i] + shift));
    if (ha.kind[i] == ParticleKind::fluid) {
      worst_u = std::max(worst_u, distance(hb.velocity[j], ha.velocity[i] + Vec3{v, 0.f, 0.f}));
      moved = std::max(moved, distance(ha.position[i], start.position[k]));
    }
  }
  EXPECT_LT(worst_x, 1e-5);  // float rounding of other sums (the grids bin shifted positions)
  EXPECT_LT(worst_u, 1e-4);
  EXPECT_GT(moved, 1e-4);    // the resting water does settle: the comparison is not trivial
}

// The container travels 0.2 m along +x in 0.4 s and stops; the water goes with it, none leaves.
TEST(MovingBoundary, MpsContainerCarriesItsWater) {
  const Scene s = parse_scene(R"({"physics": {"l0": 0.05, "dt": 0.002},
    "container": {"min": [0.025, 0.025, 0.025], "max": [0.525, 0.275, 0.525],
                  "motion": {"path": [[0, 0, 0, 0], [0.4, 0.2, 0, 0]]}},
    "fluid": [{"min": [0.025, 0.025, 0.025], "max": [0.525, 0.275, 0.175]}]})",
                              "carry.json");
  const HostParticles initial = build_particles(s);
  Context ctx(Backend::cpu);
  MpsSolver m(ctx, s, initial);
  const auto mean_x = [](const HostParticles& h) {
    double sum = 0;
    for (std::size_t i = h.counts().boundary(); i < h.size(); ++i) sum += h.position[i].x;
    return sum / static_cast<double>(h.counts().fluid);
  };
  // The water sloshes after the stop (first mode of the 0.5 m tank with 0.15 m of water: 0.93 s):
  // its centre is averaged over a period, from t = 1.0 s to 2.0 s.
  double centre = 0;
  int samples = 0;
  for (int i = 1; i <= 1000; ++i) {
    m.step();
    if (i > 500 && i % 10 == 0) {
      centre += mean_x(m.particles().to_host());
      ++samples;
    }
  }
  const HostParticles h = m.particles().to_host();
  EXPECT_EQ(m.last_stats().removed, 0u);
  EXPECT_NEAR(centre / samples - mean_x(initial), 0.2, 0.01);
  for (std::size_t i = h.counts().boundary(); i < h.size(); ++i) {
    EXPECT_GT(h.position[i].x, 0.2f);  // inside the moved walls (interior x ∈ [0.225, 0.725])
    EXPECT_LT(h.position[i].x, 0.75f);
  }
  // The walls are where the path put them, at rest.
  const BoundaryBodies b = build_boundary_bodies(s);
  for (std::size_t i = 0; i < b.position.size(); ++i) {
    EXPECT_LT(distance(h.position[i], b.position[i] + Vec3{0.2f, 0.f, 0.f}), 1e-6);
    EXPECT_EQ(norm(h.velocity[i]), 0.f);
  }
}

// A paddle turning counter-clockwise about z in a tank gives the water angular momentum about the
// paddle's axis of the same sign.
const char* paddle_json = R"({"physics": {"l0": 0.05, "dt": 0.002},
  "container": {"min": [0.025, 0.025, 0.025], "max": [0.625, 0.625, 0.425]},
  "obstacles": [{"shape": "box", "min": [0.125, 0.275, 0.025], "max": [0.525, 0.375, 0.325], "wall_layers": 1,
                 "dummy_layers": 0, "motion": {"rotation": {"axis": [0, 0, 1], "pivot": [0.325, 0.325, 0],
                 "angular_velocity": 2.0}}}],
  "fluid": [{"min": [0.025, 0.025, 0.025], "max": [0.625, 0.625, 0.275], "cut_obstacles": true}]})";

TEST(MovingBoundary, MpsPaddleStirsTheWayItTurns) {
  const Scene s = parse_scene(paddle_json, "paddle.json");
  Context ctx(Backend::cpu);
  MpsSolver m(ctx, s, build_particles(s));
  for (int i = 0; i < 150; ++i) m.step();
  const HostParticles h = m.particles().to_host();
  double lz = 0;
  for (std::size_t i = h.counts().boundary(); i < h.size(); ++i) {
    const Vec3 r = h.position[i] - Vec3{0.325f, 0.325f, 0.f}, u = h.velocity[i];
    lz += r.x * u.y - r.y * u.x;
  }
  EXPECT_GT(lz / static_cast<double>(h.counts().fluid), 1e-3);  // m²/s per particle
  // The paddle's particles turned by 0.6 rad about its axis.
  const BoundaryBodies b = build_boundary_bodies(s);
  const RigidPose p = motion_pose(s.obstacles[0].motion, 0.3);
  for (std::size_t i = 0; i < b.position.size(); ++i)
    if (b.body[i] == 1) {
      EXPECT_LT(distance(h.position[i], p.place(b.position[i])), 1e-6);
    }
  EXPECT_EQ(m.last_stats().removed, 0u);
  // The host placement (fgn eval's) gives the solver's boundary exactly, velocities included.
  const HostParticles at = boundary_at_time(s, b, m.time());
  ASSERT_EQ(at.size(), h.counts().boundary());
  for (std::size_t i = 0; i < at.size(); ++i) {
    EXPECT_EQ(at.position[i], h.position[i]) << i;
    EXPECT_EQ(at.velocity[i], h.velocity[i]) << i;
    EXPECT_EQ(at.kind[i], h.kind[i]) << i;
  }
}

TEST(MovingBoundary, FgnRunsWithAMovingContainer) {
  const Scene s = parse_scene(R"({"physics": {"l0": 0.05, "dt": 0.002},
    "container": {"min": [0.025, 0.025, 0.025], "max": [0.525, 0.275, 0.525],
                  "motion": {"path": [[0, 0, 0, 0], [0.4, 0.2, 0, 0]]}},
    "fluid": [{"min": [0.025, 0.025, 0.025], "max": [0.525, 0.275, 0.175]}]})",
                              "carry.json");
  const nn::FgnModel model = nn::load_model(test::source_path("models/fgn_default.h5"));
  Context ctx(Backend::cpu);
  FgnSolver f(ctx, s, build_particles(s), model, "models/fgn_default.h5");
  for (int i = 0; i < 100; ++i) f.step();
  const HostParticles h = f.particles().to_host();
  double ux = 0;
  for (std::size_t i = h.counts().boundary(); i < h.size(); ++i) ux += h.velocity[i].x;
  ux /= static_cast<double>(h.counts().fluid);
  EXPECT_GT(ux, 0.1);  // pushed along by the walls (0.5 m/s)
  EXPECT_EQ(f.last_stats().removed, 0u);
}

TEST(MovingBoundary, ResumedRunIsIdentical) {
  const Scene s = parse_scene(paddle_json, "paddle.json");
  const HostParticles initial = build_particles(s);
  Context ctx(Backend::cpu);
  MpsSolver whole(ctx, s, initial), first(ctx, s, initial);
  for (int i = 0; i < 60; ++i) whole.step();
  for (int i = 0; i < 23; ++i) first.step();
  MpsSolver resumed(ctx, s, first.state());
  for (int i = 23; i < 60; ++i) resumed.step();
  EXPECT_EQ(whole.state().particles.position, resumed.state().particles.position);
  EXPECT_EQ(whole.state().particles.velocity, resumed.state().particles.velocity);
}

TEST(MovingBoundary, ParticlesOfAnotherSceneAreRefused) {
  const Scene s = parse_scene(paddle_json, "paddle.json");
  Scene other = s;
  other.container.dummy_layers = 1;
  Context ctx(Backend::cpu);
  try {
    MpsSolver m(ctx, s, build_particles(other));
    FAIL() << "accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("paddle.json: moving boundaries: the particle set has"), std::string::npos);
  }
}

TEST(MovingBoundaryCuda, MpsAgreesWithCpu) {
  FGN_REQUIRE_CUDA();
  const Scene s = parse_scene(paddle_json, "paddle.json");
  const HostParticles initial = build_particles(s);
  Context cpu(Backend::cpu), gpu(Backend::cuda);
  MpsSolver a(cpu, s, initial), b(gpu, s, initial);
  for (int i = 0; i < 100; ++i) {
    a.step();
    b.step();
  }
  const HostParticles ha = a.particles().to_host(), hb = b.particles().to_host();
  ASSERT_EQ(ha.size(), hb.size());
  double worst_wall = 0, worst = 0;
  for (std::size_t i = 0; i < ha.size(); ++i) {
    const double d = distance(ha.position[i], hb.position[i]);
    if (i < ha.counts().boundary()) worst_wall = std::max(worst_wall, d);
    else worst = std::max(worst, d);
  }
  EXPECT_LT(worst_wall, 1e-6);  // the same pose, one rounding apart at most
  EXPECT_LT(worst, 1e-3);
}

TEST(MovingBoundaryCuda, FgnAgreesWithCpu) {
  FGN_REQUIRE_CUDA();
  const Scene s = parse_scene(paddle_json, "paddle.json");
  const HostParticles initial = build_particles(s);
  const nn::FgnModel model = nn::load_model(test::source_path("models/fgn_default.h5"));
  Context cpu(Backend::cpu), gpu(Backend::cuda);
  FgnSolver a(cpu, s, initial, model, "default"), b(gpu, s, initial, model, "default");
  for (int i = 0; i < 50; ++i) {
    a.step();
    b.step();
  }
  const HostParticles ha = a.particles().to_host(), hb = b.particles().to_host();
  ASSERT_EQ(ha.size(), hb.size());
  double worst = 0;
  for (std::size_t i = 0; i < ha.size(); ++i) worst = std::max(worst, distance(ha.position[i], hb.position[i]));
  EXPECT_LT(worst, 1e-3);
}

}  // namespace
}  // namespace fgn
