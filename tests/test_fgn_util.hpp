// Helpers shared by the FGN tests: a model of untrained nets and MPS labels of a small scene.
#pragma once

#include <gtest/gtest.h>

#include <cstdint>
#include <string>

#include "fgn/context.hpp"
#include "fgn/dataset.hpp"
#include "fgn/label_recorder.hpp"
#include "fgn/mps.hpp"
#include "fgn/nn/model.hpp"
#include "fgn/scene.hpp"

namespace fgn::test {

// A path in the test build folder.
inline std::string temp_path(const std::string& name) { return std::string(FGN_BINARY_DIR) + "/" + name; }

// A path in the test build folder that belongs to the running test alone: ctest runs each test in a
// process of its own and several at once, so a file that more than one test makes for itself (a
// dataset cached per process) is named after the test that makes it.
inline std::string test_temp_path(const std::string& name) {
  const ::testing::TestInfo* info = ::testing::UnitTest::GetInstance()->current_test_info();
  if (info == nullptr) return temp_path(name);
  std::string owner = std::string(info->test_suite_name()) + "." + info->name();
  for (char& c : owner)
    if (c == '/') c = '_';  // parameterised tests
  return temp_path(owner + "." + name);
}

// The three nets with the paper's architecture and fresh weights (seeded), their outputs scaled down
// so that the untrained nets stay a perturbation of free fall.
inline nn::FgnModel untrained_model(float l0, std::uint64_t seed) {
  nn::FgnModel m;
  m.l0 = l0;
  m.dt = 0.002f;
  for (nn::NetRole r : {nn::NetRole::advection, nn::NetRole::collision, nn::NetRole::pressure}) {
    m.slot(r) = nn::new_net(r, nn::default_config(r), nn::default_cutoff(r), seed);
    for (float& s : m.slot(r)->output_std) s = 1e-3f;
  }
  return m;
}

// Writes the MPS labels of `scene`, every step for `steps` steps, as one training scene of `path`.
inline void write_mps_labels(const std::string& path, const Scene& scene, int steps) {
  const HostParticles initial = build_particles(scene);
  Context ctx(Backend::cpu);
  MpsSolver solver(ctx, scene, initial);
  DatasetWriter writer(path, true);
  writer.begin_scene(dataset_scene_info(scene, solver.lattice(), "train"), initial);
  LabelRecorder rec(scene.solver.mps.surface_beta, solver.lattice().n0, 1,
                    [&](const LabelFrame& f) { writer.write_frame(f); });
  solver.set_observer(&rec);
  for (int i = 0; i < steps; ++i) solver.step();
  writer.end_scene();
  writer.close();
}

// A column collapsing in a small tank, with a second block falling on it (close pairs): the scene of
// the FGN and training tests.
inline constexpr const char* small_tank_scene = R"({
  "physics": {"l0": 0.05, "dt": 0.002},
  "container": {"min": [0.025, 0.025, 0.025], "max": [0.725, 0.275, 0.625]},
  "fluid": [{"shape": "box", "min": [0.025, 0.025, 0.025], "max": [0.275, 0.275, 0.375]},
            {"shape": "box", "min": [0.425, 0.025, 0.325], "max": [0.575, 0.175, 0.475]}],
  "run": {"steps": 40}
})";

inline Scene small_tank() { return parse_scene(small_tank_scene, "small tank scene"); }

// MPS labels of the small tank, every step for 40 steps: made once per test process, by the first
// test that asks.
inline const std::string& small_tank_labels() {
  static const std::string path = [] {
    const std::string p = test_temp_path("small_tank_labels.h5");
    write_mps_labels(p, small_tank(), 40);
    return p;
  }();
  return path;
}

}  // namespace fgn::test
