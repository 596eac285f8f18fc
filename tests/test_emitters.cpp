// Emitters and sinks: the layer geometry and schedule by hand, particle counts and ids of runs with
// inflow and outflow on both solvers, a resumed run identical to an uninterrupted one, the CUDA path
// against the CPU path, and the scene errors.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <set>
#include <string>
#include <vector>

#include "fgn/context.hpp"
#include "fgn/error.hpp"
#include "fgn/fgn_solver.hpp"
#include "fgn/mps.hpp"
#include "fgn/scene.hpp"
#include "test_fgn_util.hpp"
#include "test_util.hpp"

namespace fgn {
namespace {

TEST(Emitters, LayerGeometry) {
  Emitter disc;
  disc.center = {1.f, 2.f, 3.f};
  disc.velocity = {2.f, 0.f, 0.f};
  disc.radius = 0.125f;
  const std::vector<Vec3> d = emitter_layer(disc, 0.05f);
  // Lattice offsets (i, j) l0 with i² + j² < 6.25: the 5 x 5 square less its 4 corners.
  EXPECT_EQ(d.size(), 21u);
  for (const Vec3& p : d) {
    EXPECT_FLOAT_EQ(p.x, 1.f);  // in the plane normal to the velocity
    EXPECT_LT(std::hypot(p.y - 2.f, p.z - 3.f), 0.125f);
  }
  Emitter rect;
  rect.shape = Emitter::Shape::rect;
  rect.center = {0.f, 0.f, 1.f};
  rect.velocity = {0.f, 0.f, -1.f};
  rect.size[0] = 0.2f;  // along x
  rect.size[1] = 0.1f;  // along y
  const std::vector<Vec3> r = emitter_layer(rect, 0.05f);
  ASSERT_EQ(r.size(), 8u);
  std::set<std::pair<int, int>> cells;
  for (const Vec3& p : r) {
    EXPECT_FLOAT_EQ(p.z, 1.f);
    cells.insert({static_cast<int>(std::lround(p.x / 0.025f)), static_cast<int>(std::lround(p.y / 0.025f))});
  }
  // Half a spacing inside the edges: x = ±0.025, ±0.075 and y = ±0.025.
  EXPECT_EQ(cells, (std::set<std::pair<int, int>>{{-3, -1}, {-1, -1}, {1, -1}, {3, -1}, {-3, 1}, {-1, 1}, {1, 1}, {3, 1}}));
}

TEST(Emitters, Schedule) {
  Emitter e;
  e.velocity = {0.f, 1.f, 0.f};  // a layer every l0/|v| = 0.05 s
  e.radius = 0.1f;
  e.start = 0.1;
  e.end = 0.2;
  EXPECT_EQ(emitter_layers_by(e, 0.05f, 0.0), 0);
  EXPECT_EQ(emitter_layers_by(e, 0.05f, 0.0999), 0);
  EXPECT_EQ(emitter_layers_by(e, 0.05f, 0.1), 1);
  EXPECT_EQ(emitter_layers_by(e, 0.05f, 0.149), 1);
  EXPECT_EQ(emitter_layers_by(e, 0.05f, 0.15), 2);
  EXPECT_EQ(emitter_layers_by(e, 0.05f, 0.2), 3);
  EXPECT_EQ(emitter_layers_by(e, 0.05f, 5.0), 3);  // none after end
}

// A 1.0 x 0.5 m open tank filled from above by a 0.5 x 0.25 m rect emitter pointing down at 1 m/s (a
// layer every 25 steps), with a sink over the right fifth of the floor.
const char* fill_json = R"({
  "physics": {"l0": 0.05, "dt": 0.002},
  "container": {"min": [0.025, 0.025, 0.025], "max": [1.025, 0.525, 1.025]},
  "emitters": [{"shape": "rect", "center": [0.375, 0.275, 0.8], "velocity": [0, 0, -1], "size": [0.5, 0.25]}],
  "sinks": [{"min": [0.825, 0.025, 0.0], "max": [1.025, 0.525, 0.3]}]
})";

template <class Solver>
void expect_counts_and_ids(Solver& s, const Scene& scene, std::size_t initial_particles, int steps) {
  std::set<std::uint32_t> ids;
  for (int k = 0; k < steps; ++k) s.step();
  const auto& st = s.last_stats();
  const std::size_t layer = emitter_layer(scene.emitters[0], scene.physics.l0).size();
  const auto due = static_cast<std::size_t>(emitter_layers_by(scene.emitters[0], scene.physics.l0, (steps - 1) * 0.002));
  EXPECT_EQ(st.emitted, due * layer);
  EXPECT_EQ(st.fluid + st.removed, st.emitted);  // no initial fluid
  const HostParticles h = s.particles().to_host();
  std::vector<std::uint32_t> id(h.size());
  s.particles().id.copy_to_host(id.data());
  for (std::size_t i = s.particles().fluid_begin(); i < h.size(); ++i) {
    EXPECT_GE(id[i], initial_particles);
    EXPECT_LT(id[i], initial_particles + st.emitted);
    EXPECT_TRUE(ids.insert(id[i]).second) << "id " << id[i] << " twice";
  }
}

TEST(Emitters, MpsFillsTheTankAndTheSinkDrains) {
  const Scene scene = parse_scene(fill_json, "fill.json");
  const HostParticles initial = build_particles(scene);
  ASSERT_EQ(initial.counts().fluid, 0u);
  Context ctx(Backend::cpu);
  MpsSolver s(ctx, scene, initial);
  // 300 steps: the layers due by the last step's start (0.598 s), 12 of 50; the first have reached
  // the floor and spread into the sink.
  expect_counts_and_ids(s, scene, initial.size(), 300);
  EXPECT_EQ(s.last_stats().emitted, 12u * 50u);
  EXPECT_EQ(emitted_in_steps(scene, 300), s.last_stats().emitted);  // what the memory check plans for
  EXPECT_GT(s.last_stats().drained, 0u);
  EXPECT_EQ(s.last_stats().drained, s.last_stats().removed);  // nothing left the domain
  const HostParticles h = s.particles().to_host();
  for (std::size_t i = s.particles().fluid_begin(); i < h.size(); ++i) EXPECT_LT(h.position[i].z, 0.85f);
}

TEST(Emitters, FgnRunsWithInflowAndOutflow) {
  const Scene scene = parse_scene(fill_json, "fill.json");
  const HostParticles initial = build_particles(scene);
  Context ctx(Backend::cpu);
  FgnSolver s(ctx, scene, initial, test::untrained_model(0.05f, 3), "test model");
  expect_counts_and_ids(s, scene, initial.size(), 120);
}

TEST(Emitters, ResumedRunIsIdentical) {
  const Scene scene = parse_scene(fill_json, "fill.json");
  const HostParticles initial = build_particles(scene);
  Context ctx(Backend::cpu);
  MpsSolver whole(ctx, scene, initial);
  for (int i = 0; i < 90; ++i) whole.step();
  MpsSolver first(ctx, scene, initial);
  for (int i = 0; i < 37; ++i) first.step();  // between two layers (every 25 steps)
  MpsSolver resumed(ctx, scene, first.state());
  for (int i = 37; i < 90; ++i) resumed.step();
  const SolverState a = whole.state(), b = resumed.state();
  ASSERT_EQ(a.particles.size(), b.particles.size());
  EXPECT_EQ(a.particles.position, b.particles.position);
  EXPECT_EQ(a.id, b.id);
  EXPECT_EQ(whole.last_stats().emitted, resumed.last_stats().emitted);
}

TEST(EmittersCuda, MpsAgreesWithCpu) {
  FGN_REQUIRE_CUDA();
  const Scene scene = parse_scene(fill_json, "fill.json");
  const HostParticles initial = build_particles(scene);
  Context cpu(Backend::cpu), gpu(Backend::cuda);
  MpsSolver a(cpu, scene, initial), b(gpu, scene, initial);
  for (int i = 0; i < 120; ++i) {
    a.step();
    b.step();
  }
  EXPECT_EQ(a.last_stats().emitted, b.last_stats().emitted);
  EXPECT_EQ(a.last_stats().fluid, b.last_stats().fluid);
  const HostParticles ha = a.particles().to_host(), hb = b.particles().to_host();
  ASSERT_EQ(ha.size(), hb.size());
  double worst = 0;
  for (std::size_t i = 0; i < ha.size(); ++i) worst = std::max(worst, static_cast<double>(norm(ha.position[i] - hb.position[i])));
  EXPECT_LT(worst, 1e-3);  // 0.24 s of a pressure solve in float on two backends
}

TEST(Emitters, SceneErrorsNameTheKey) {
  const auto error_of = [](const std::string& emitters, const std::string& sinks = "[]") {
    try {
      (void)parse_scene(R"({"container": {"min": [0, 0, 0], "max": [1, 1, 1]}, "emitters": )" + emitters +
                            R"(, "sinks": )" + sinks + "}",
                        "e.json");
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  EXPECT_NE(error_of(R"([{"center": [0.5, 0.5, 0.5], "velocity": [0, 0, 0], "radius": 0.1}])")
                .find("emitters[0].velocity: must not be zero"),
            std::string::npos);
  EXPECT_NE(error_of(R"([{"shape": "rect", "center": [0.5, 0.5, 0.5], "velocity": [1, 1, 0], "size": [0.2, 0.2]}])")
                .find("emitters[0].velocity: must lie along a coordinate axis"),
            std::string::npos);
  EXPECT_NE(error_of(R"([{"center": [0.5, 0.5, 0.5], "velocity": [0, 0, -1], "radius": 0.1, "start": 1, "end": 0.5}])")
                .find("emitters[0].end: must exceed start"),
            std::string::npos);
  EXPECT_NE(error_of(R"([{"shape": "rect", "center": [0.5, 0.5, 0.5], "velocity": [0, 0, -1], "size": [0.01, 0.01]}])")
                .find("emitters[0]: its layer holds no particle"),
            std::string::npos);
  EXPECT_NE(error_of(R"([{"center": [0.5, 0.5, 0.5], "velocity": [0, 0, -1], "size": [1, 1]}])")
                .find("emitters[0].size: unknown key"),
            std::string::npos);
  const std::string box = R"({"min": [0, 0, 0], "max": [1, 1, 1]})";
  EXPECT_NE(error_of("[]", "[" + box + "," + box + "," + box + "," + box + "," + box + "]").find("sinks: at most 4 sinks"),
            std::string::npos);
}

}  // namespace
}  // namespace fgn
