// Checkpoint and restart: a run continued from a solver's saved state (through a checkpoint file)
// takes bit for bit the steps the uninterrupted run takes, for MPS (with the CG warm start and with
// particles leaving the domain) and for FGN, on the CPU; checkpoint files round-trip and refuse bad
// input; a run that does not match its checkpoint is told what differs; a trajectory continued at
// a checkpoint drops the later frames and appends after the ones it keeps.
#include <gtest/gtest.h>

#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "fgn/checkpoint.hpp"
#include "fgn/error.hpp"
#include "fgn/fgn_solver.hpp"
#include "fgn/mps.hpp"
#include "fgn/nn/model.hpp"
#include "fgn/scene.hpp"
#include "fgn/trajectory.hpp"
#include "test_fgn_util.hpp"
#include "test_util.hpp"

namespace fgn {
namespace {

using test::temp_path;

// A dam break with the CG warm start (the pressure is carried from step to step).
const char* warm_dam_json = R"({
  "name": "ckpt_dam",
  "container": {"min": [0.025, 0.025, 0.025], "max": [1.025, 0.225, 0.625]},
  "fluid": [{"shape": "box", "min": [0.025, 0.025, 0.025], "max": [0.325, 0.225, 0.425]}],
  "solver": {"mps": {"cg_warm_start": true}}
})";

// A block falling out of a domain without a container: particles are removed, and the domain comes
// from the initial fluid's bounds unless the state carries it.
const char* free_fall_json = R"({
  "fluid": [{"shape": "box", "min": [0.0, 0.0, 0.0], "max": [0.2, 0.2, 0.2]}],
  "domain": {"min": [-0.5, -0.5, -0.1], "max": [0.5, 0.5, 0.5]}
})";

// The column collapse of the FGN solver tests, with a block falling on it (close pairs).
const char* fgn_json = R"({
  "physics": {"l0": 0.05, "dt": 0.002},
  "container": {"min": [0.025, 0.025, 0.025], "max": [0.725, 0.275, 0.625]},
  "fluid": [{"shape": "box", "min": [0.025, 0.025, 0.025], "max": [0.275, 0.275, 0.375]},
            {"shape": "box", "min": [0.425, 0.025, 0.325], "max": [0.575, 0.175, 0.475]}]
})";

template <class T>
bool same_bytes(const std::vector<T>& a, const std::vector<T>& b) {
  return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(T)) == 0);
}

void expect_identical(const SolverState& a, const SolverState& b) {
  EXPECT_EQ(a.step, b.step);
  EXPECT_EQ(a.removed, b.removed);
  ASSERT_EQ(a.particles.size(), b.particles.size());
  EXPECT_TRUE(same_bytes(a.particles.position, b.particles.position)) << "positions differ";
  EXPECT_TRUE(same_bytes(a.particles.velocity, b.particles.velocity)) << "velocities differ";
  EXPECT_TRUE(same_bytes(a.pressure, b.pressure)) << "pressures differ";
  EXPECT_TRUE(same_bytes(a.number_density, b.number_density)) << "number densities differ";
  EXPECT_TRUE(same_bytes(a.id, b.id)) << "ids (row order) differ";
  EXPECT_EQ(a.lattice.n0, b.lattice.n0);
  EXPECT_EQ(a.lattice.n0_lap, b.lattice.n0_lap);
  EXPECT_EQ(a.lattice.lambda, b.lattice.lambda);
}

// Through a checkpoint file, as fgn simulate --resume does.
SolverState through_file(const SolverState& s, const std::string& name) {
  Checkpoint ck;
  ck.run.solver = "test";
  ck.run.dt = 0.002;
  ck.state = s;
  const std::string path = temp_path(name);
  write_checkpoint(path, ck);
  return read_checkpoint(path).state;
}

void expect_mps_resume_identical(const Scene& scene, std::int64_t k1, std::int64_t k, const std::string& name) {
  const HostParticles initial = build_particles(scene);
  Context ctx(Backend::cpu);
  MpsSolver whole(ctx, scene, initial);
  for (std::int64_t i = 0; i < k; ++i) whole.step();

  SolverState saved;
  {
    MpsSolver first(ctx, scene, initial);
    for (std::int64_t i = 0; i < k1; ++i) first.step();
    saved = through_file(first.state(), name);
  }
  EXPECT_EQ(saved.step, k1);
  MpsSolver resumed(ctx, scene, saved);
  EXPECT_EQ(resumed.steps_taken(), k1);
  EXPECT_DOUBLE_EQ(resumed.time(), static_cast<double>(k1) * scene.physics.dt);
  for (std::int64_t i = k1; i < k; ++i) resumed.step();
  expect_identical(whole.state(), resumed.state());
  EXPECT_EQ(whole.last_stats().cg_iterations, resumed.last_stats().cg_iterations);
  EXPECT_EQ(whole.last_stats().removed, resumed.last_stats().removed);
}

TEST(Checkpoint, MpsResumedRunIsBitIdenticalWithWarmStart) {
  const Scene scene = parse_scene(warm_dam_json, "warm dam");
  ASSERT_TRUE(scene.solver.mps.cg_warm_start);
  // 23 is off the reordering (every 20) and removal (every 10) schedules; 50 crosses both.
  expect_mps_resume_identical(scene, 23, 50, "ckpt_mps_warm.ckpt.h5");
}

TEST(Checkpoint, MpsResumedRunIsBitIdenticalWhileParticlesLeave) {
  const Scene scene = parse_scene(free_fall_json, "free fall");
  expect_mps_resume_identical(scene, 97, 130, "ckpt_mps_free_fall.ckpt.h5");
  // The continued run did remove particles after the checkpoint.
  const HostParticles initial = build_particles(scene);
  Context ctx(Backend::cpu);
  MpsSolver s(ctx, scene, initial);
  for (int i = 0; i < 130; ++i) s.step();
  EXPECT_GT(s.last_stats().removed, 0u);
}

TEST(Checkpoint, FgnResumedRunIsBitIdentical) {
  const Scene scene = parse_scene(fgn_json, "fgn scene");
  const nn::FgnModel model = test::untrained_model(0.05f, 11);
  const HostParticles initial = build_particles(scene);
  Context ctx(Backend::cpu);
  FgnSolver whole(ctx, scene, initial, model, "test model");
  for (int i = 0; i < 33; ++i) whole.step();

  SolverState saved;
  {
    FgnSolver first(ctx, scene, initial, model, "test model");
    for (int i = 0; i < 13; ++i) first.step();
    saved = through_file(first.state(), "ckpt_fgn.ckpt.h5");
  }
  // The lattice constants are the initial lattice's, not the current state's.
  EXPECT_EQ(saved.lattice.n0, whole.lattice().n0);
  FgnSolver resumed(ctx, scene, saved, model, "test model");
  for (int i = 13; i < 33; ++i) resumed.step();
  expect_identical(whole.state(), resumed.state());
  EXPECT_EQ(whole.last_stats().collision_pairs, resumed.last_stats().collision_pairs);
}

TEST(Checkpoint, FileRoundTripsAndRefusesBadFiles) {
  const Scene scene = parse_scene(warm_dam_json, "warm dam");
  Context ctx(Backend::cpu);
  MpsSolver s(ctx, scene, build_particles(scene));
  for (int i = 0; i < 3; ++i) s.step();
  Checkpoint ck;
  ck.run.solver = "mps";
  ck.run.backend = "cpu";
  ck.run.scene_file = "scene.json";
  ck.run.scene_hash = "fnv1a64:0123456789abcdef";
  ck.run.dt = scene.physics.dt;
  ck.run.cg_tolerance = 1e-5;
  ck.run.cg_max_iterations = 300;
  ck.run.guard = true;
  ck.scene_text = warm_dam_json;
  ck.state = s.state();
  const std::string path = temp_path("ckpt_roundtrip.ckpt.h5");
  write_checkpoint(path, ck);
  EXPECT_FALSE(std::filesystem::exists(path + ".tmp"));
  const Checkpoint r = read_checkpoint(path);
  expect_identical(ck.state, r.state);
  EXPECT_EQ(r.state.domain.min.x, ck.state.domain.min.x);
  EXPECT_EQ(r.state.domain.max.z, ck.state.domain.max.z);
  EXPECT_EQ(r.run.solver, "mps");
  EXPECT_EQ(r.run.scene_hash, ck.run.scene_hash);
  EXPECT_EQ(r.run.dt, ck.run.dt);
  EXPECT_EQ(r.run.cg_max_iterations, 300);
  EXPECT_TRUE(r.run.guard);
  EXPECT_EQ(r.scene_text, ck.scene_text);
  EXPECT_TRUE(checkpoint_mismatches(ck.run, r.run).empty());
  // Rewriting replaces it.
  ck.state.step = 7;
  write_checkpoint(path, ck);
  EXPECT_EQ(read_checkpoint(path).state.step, 7);

  EXPECT_THROW(read_checkpoint(temp_path("ckpt_missing.ckpt.h5")), Error);
  {
    std::ofstream(temp_path("ckpt_not_hdf5.ckpt.h5")) << "not a checkpoint";
  }
  EXPECT_THROW(read_checkpoint(temp_path("ckpt_not_hdf5.ckpt.h5")), Error);
  // Another HDF5 file (a trajectory) is named as not a checkpoint.
  const std::string traj = temp_path("ckpt_other.h5");
  {
    TrajectoryWriterOptions o;
    o.overwrite = true;
    TrajectoryWriter w(traj, {}, HostParticles{}, o);
  }
  try {
    read_checkpoint(traj);
    FAIL() << "a trajectory read as a checkpoint";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("not an fgn checkpoint"), std::string::npos) << e.what();
  }
  // An inconsistent state is refused before anything is written.
  Checkpoint broken = ck;
  broken.state.pressure.pop_back();
  EXPECT_THROW(write_checkpoint(temp_path("ckpt_broken.ckpt.h5"), broken), Error);
  EXPECT_FALSE(std::filesystem::exists(temp_path("ckpt_broken.ckpt.h5")));
}

TEST(Checkpoint, MismatchesNameWhatDiffers) {
  CheckpointRun a;
  a.solver = "fgn";
  a.backend = "cpu";
  a.scene_file = "a.json";
  a.scene_hash = "fnv1a64:1";
  a.model_file = "m.h5";
  a.model_hash = "fnv1a64:2";
  a.dt = 0.002f;
  EXPECT_TRUE(checkpoint_mismatches(a, a).empty());
  CheckpointRun b = a;
  b.model_file = "moved/m.h5";  // the same content elsewhere is the same model
  EXPECT_TRUE(checkpoint_mismatches(a, b).empty());
  b.dt = 0.001f;
  b.scene_hash = "fnv1a64:3";
  b.model_hash = "fnv1a64:4";
  b.backend = "cuda";
  b.guard = true;
  const std::vector<std::string> d = checkpoint_mismatches(a, b);
  ASSERT_EQ(d.size(), 5u);
  std::string all;
  for (const std::string& s : d) all += s + "\n";
  for (const char* word : {"dt", "scene file", "model", "backend", "guard"})
    EXPECT_NE(all.find(word), std::string::npos) << word << " not named in:\n" << all;
  b = a;
  b.solver = "mps";
  ASSERT_EQ(checkpoint_mismatches(a, b).size(), 1u);
  EXPECT_NE(checkpoint_mismatches(a, b)[0].find("solver"), std::string::npos);
  // The CG settings matter to MPS only.
  CheckpointRun m = a;
  m.solver = "mps";
  CheckpointRun n = m;
  n.cg_tolerance = 1e-3;
  n.cg_max_iterations = 10;
  EXPECT_EQ(checkpoint_mismatches(m, n).size(), 2u);
  EXPECT_TRUE(checkpoint_mismatches(CheckpointRun{a}, [&] {
                CheckpointRun x = a;
                x.cg_tolerance = 1e-3;
                return x;
              }())
                  .empty());
}

TEST(Checkpoint, PathAndContentHash) {
  EXPECT_EQ(checkpoint_path("out/run.h5"), "out/run.ckpt.h5");
  EXPECT_EQ(checkpoint_path("run"), "run.ckpt.h5");
  const std::string a = temp_path("ckpt_hash_a.txt"), b = temp_path("ckpt_hash_b.txt");
  std::ofstream(a) << "{\"name\": \"a\"}";
  std::ofstream(b) << "{\"name\": \"b\"}";
  EXPECT_EQ(file_content_hash({a}), file_content_hash({a}));
  EXPECT_NE(file_content_hash({a}), file_content_hash({b}));
  EXPECT_NE(file_content_hash({a}), file_content_hash({a, b}));
  EXPECT_EQ(file_content_hash({a}).rfind("fnv1a64:", 0), 0u);
  EXPECT_THROW(file_content_hash({temp_path("ckpt_hash_missing.txt")}), Error);
}

// ---- continuing a trajectory ------------------------------------------------------------------

TrajectoryFrame make_frame(std::int64_t step, std::size_t n, float salt) {
  TrajectoryFrame f;
  f.step = step;
  f.time = 0.002 * static_cast<double>(step);
  for (std::size_t i = 0; i < n; ++i) {
    const float v = salt + static_cast<float>(i);
    f.position.push_back({v, v + 0.5f, v + 0.25f});
    f.velocity.push_back({-v, 2 * v, 0.125f});
    f.pressure.push_back(3 * v);
    f.number_density.push_back(v / 7);
    f.id.push_back(static_cast<std::uint32_t>(i * 3 + static_cast<std::size_t>(step)));
  }
  return f;
}

void expect_frame_eq(const TrajectoryFrame& a, const TrajectoryFrame& b) {
  EXPECT_EQ(a.step, b.step);
  EXPECT_EQ(a.time, b.time);
  EXPECT_TRUE(same_bytes(a.position, b.position));
  EXPECT_TRUE(same_bytes(a.velocity, b.velocity));
  EXPECT_TRUE(same_bytes(a.pressure, b.pressure));
  EXPECT_TRUE(same_bytes(a.number_density, b.number_density));
  EXPECT_TRUE(same_bytes(a.id, b.id));
}

std::size_t count_of(const std::string& text, const std::string& what) {
  std::size_t n = 0;
  for (std::size_t at = text.find(what); at != std::string::npos; at = text.find(what, at + 1)) ++n;
  return n;
}

void check_continuation(bool compress) {
  const std::string path = temp_path(compress ? "ckpt_traj_compressed.h5" : "ckpt_traj.h5");
  HostParticles boundary;
  boundary.push_back({0, 0, 0}, {}, ParticleKind::dummy);
  boundary.push_back({1, 0, 0}, {}, ParticleKind::wall);
  TrajectoryWriterOptions o;
  o.overwrite = true;
  o.compress = compress;
  o.chunk_particles = 16;
  TrajectoryMetadata md;
  md.scene = "continued";
  md.dt = 0.002;
  {
    TrajectoryWriter w(path, md, boundary, o);
    for (int k = 0; k < 10; ++k) w.write_frame(make_frame(10 * k, 5 + 3 * static_cast<std::size_t>(k), 0.f));
  }
  // A checkpoint at step 45: frames 50..90 are simulated again, differently here.
  std::vector<TrajectoryFrame> expected;
  {
    TrajectoryReader r(path);
    for (std::size_t k = 0; k < 5; ++k) expected.push_back(r.read_frame(k));
  }
  TrajectoryWriterOptions ro;  // the file's compression and chunks are kept whatever these say
  {
    TrajectoryWriter w = TrajectoryWriter::reopen(path, 45, ro);
    EXPECT_EQ(w.frames_written(), 5u);
    EXPECT_THROW(w.write_frame(make_frame(40, 3, 1.f)), Error);  // steps must still increase
    for (int k = 5; k < 8; ++k) {
      expected.push_back(make_frame(10 * k, 4 + static_cast<std::size_t>(k), 100.f));
      w.write_frame(expected.back());
    }
  }
  // Reopened again at its last step: nothing dropped, one more frame.
  {
    TrajectoryWriter w = TrajectoryWriter::reopen(path, 70, ro);
    EXPECT_EQ(w.frames_written(), 8u);
    expected.push_back(make_frame(75, 0, 0.f));  // an empty frame
    w.write_frame(expected.back());
    expected.push_back(make_frame(80, 20, 7.f));
    w.write_frame(expected.back());
  }
  TrajectoryReader r(path);
  ASSERT_EQ(r.num_frames(), expected.size());
  EXPECT_EQ(r.metadata().scene, "continued");
  EXPECT_EQ(r.boundary().size(), 2u);
  for (std::size_t k = 0; k < expected.size(); ++k) expect_frame_eq(r.read_frame(k), expected[k]);
  for (std::size_t k = 1; k < expected.size(); ++k) {
    const TrajectoryFrameInfo a = r.frame_info(k - 1), b = r.frame_info(k);
    if (compress) {
      if (b.count > 0) {
        EXPECT_EQ(b.offset % 16, 0u) << "frame " << k;
      }
    } else if (a.count > 0) {
      EXPECT_EQ(b.offset, a.offset + a.count) << "frame " << k << " is not stored after frame " << k - 1;
    }
  }
  std::ifstream x(trajectory_xdmf_path(path));
  std::stringstream text;
  text << x.rdbuf();
  EXPECT_EQ(count_of(text.str(), "<Time "), expected.size());
  EXPECT_NE(text.str().find("step_80"), std::string::npos);
  EXPECT_EQ(count_of(text.str(), "step_90"), 0u);
}

TEST(TrajectoryResume, DropsFramesAfterTheCheckpointAndAppends) { check_continuation(false); }
TEST(TrajectoryResume, DropsFramesAfterTheCheckpointAndAppendsCompressed) { check_continuation(true); }

TEST(TrajectoryResume, RefusesWhatIsNotATrajectory) {
  EXPECT_THROW(TrajectoryWriter::reopen(temp_path("ckpt_no_such_traj.h5"), 10), Error);
  const std::string p = temp_path("ckpt_not_traj.h5");
  std::ofstream(p) << "text";
  EXPECT_THROW(TrajectoryWriter::reopen(p, 10), Error);
}

}  // namespace
}  // namespace fgn
