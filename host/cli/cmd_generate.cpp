// `fgn generate SCENE...`: runs the MPS solver on a set of scenes and writes their training labels
// (DESIGN.md §3) into one dataset file (docs/dataset_format.md).
#include <cstdio>
#include <memory>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "cli/commands.hpp"
#include "cli/progress.hpp"
#include "fgn/backend.hpp"
#include "fgn/context.hpp"
#include "fgn/dataset.hpp"
#include "fgn/error.hpp"
#include "fgn/label_recorder.hpp"
#include "fgn/mps.hpp"
#include "fgn/scene.hpp"

namespace fgn::cli {
namespace {

struct GenerateOptions {
  std::vector<std::string> scenes;
  std::string out;
  std::string split = "train";
  std::string backend = "auto";
  std::int64_t steps = -1;
  std::int64_t every = 1;
  bool overwrite = false;
  bool quiet = false;
  // Advection-generalisation sets: every scene run `repeat` times with gravity magnitude and
  // viscosity drawn uniformly from the ranges (paper Table 2: g in [1, 100], ν in [0.001, 0.1]).
  bool random_physics = false;
  std::uint64_t seed = 0;
  std::vector<double> gravity_range{1.0, 100.0};
  std::vector<double> viscosity_range{0.001, 0.1};
  int repeat = 1;
};

int run_generate(const GenerateOptions& o) {
  const Backend backend = resolve_backend(o.backend);
  FGN_EXPECTS(o.gravity_range.size() == 2 && o.gravity_range[0] > 0 && o.gravity_range[0] <= o.gravity_range[1],
              "--gravity-range needs LO,HI with 0 < LO <= HI");
  FGN_EXPECTS(o.viscosity_range.size() == 2 && o.viscosity_range[0] >= 0 && o.viscosity_range[0] <= o.viscosity_range[1],
              "--viscosity-range needs LO,HI with 0 <= LO <= HI");
  struct Job {
    Scene scene;
    std::string source;
  };
  std::vector<Job> jobs;
  std::mt19937_64 rng(o.seed);
  std::uniform_real_distribution<double> ug(o.gravity_range[0], o.gravity_range[1]);
  std::uniform_real_distribution<double> unu(o.viscosity_range[0], o.viscosity_range[1]);
  std::int64_t total_steps = 0;
  for (const std::string& path : o.scenes) {
    const Scene base = load_scene(path);
    // Training data hold the boundary once, at rest (docs/dataset_format.md).
    FGN_EXPECTS(!has_moving_boundaries(base), path,
                ": a scene with moving boundaries cannot make training data (datasets store a static boundary)");
    for (int r = 0; r < o.repeat; ++r) {
      Job j{base, path};
      if (o.steps >= 0) j.scene.run.steps = o.steps;
      if (o.random_physics) {
        const double g = ug(rng), nu = unu(rng);
        j.scene.physics.gravity = {0.f, 0.f, static_cast<float>(-g)};
        j.scene.physics.viscosity = static_cast<float>(nu);
        char buf[96];
        std::snprintf(buf, sizeof buf, "_g%.2f_nu%.4f", g, nu);
        j.scene.name += buf;
      }
      total_steps += j.scene.run.steps;
      jobs.push_back(std::move(j));
    }
  }

  DatasetWriter writer(o.out, o.overwrite);
  Progress progress("step", total_steps, o.quiet);
  std::int64_t done = 0, frames = 0;
  int failed = 0;
  for (std::size_t k = 0; k < jobs.size(); ++k) {
    const Scene& scene = jobs[k].scene;
    const HostParticles initial = build_particles(scene);
    Context ctx(backend);
    MpsSolver solver(ctx, scene, initial);
    DatasetSceneInfo info = dataset_scene_info(scene, solver.lattice(), o.split);
    info.source = jobs[k].source;
    writer.begin_scene(info, initial);
    LabelRecorder recorder(scene.solver.mps.surface_beta, solver.lattice().n0, o.every,
                           [&](const LabelFrame& f) { writer.write_frame(f); });
    solver.set_observer(&recorder);
    std::string stopped;
    try {
      while (solver.steps_taken() < scene.run.steps) {
        solver.step();
        ++done;
        std::ostringstream detail;
        detail << "scene " << k + 1 << "/" << jobs.size() << " " << scene.name << ", CG "
               << solver.last_stats().cg_iterations << " it";
        progress.update(done, detail.str());
      }
    } catch (const SimulationError& e) {
      // The frames recorded before the failing step are good labels; the scene says why it ended.
      stopped = e.what();
      ++failed;
      done += scene.run.steps - solver.steps_taken();
      progress.finish();
      std::fprintf(stderr, "fgn generate: scene %s stopped early: %s\n", scene.name.c_str(), e.what());
    }
    frames += recorder.frames_recorded();
    writer.end_scene(stopped);
  }
  progress.finish();
  writer.close();
  if (!o.quiet)
    std::fprintf(stderr, "done: %zu scenes, %lld frames in %s (%.1f s)%s\n", jobs.size(), static_cast<long long>(frames),
                 o.out.c_str(), progress.elapsed_s(), failed ? "; some scenes stopped early (see above)" : "");
  return 0;
}

}  // namespace

void add_generate_command(CLI::App& app) {
  auto o = std::make_shared<GenerateOptions>();
  auto* cmd = app.add_subcommand("generate", "Run MPS on scenes and write their training labels (HDF5 dataset)");
  cmd->add_option("scenes", o->scenes, "Scene files (JSON)")->required()->check(CLI::ExistingFile);
  cmd->add_option("-o,--out", o->out, "Dataset file to write")->required();
  cmd->add_option("--split", o->split, "Name of the split stored with each scene (train, test, ...)")->capture_default_str();
  cmd->add_option("--backend", o->backend, "auto, cpu or cuda")->check(CLI::IsMember({"auto", "cpu", "cuda"}))->capture_default_str();
  cmd->add_option("--steps", o->steps, "Steps per scene (default: each scene's run.steps)")->check(CLI::NonNegativeNumber);
  cmd->add_option("--every", o->every, "Record every N-th step")->check(CLI::PositiveNumber)->capture_default_str();
  cmd->add_flag("--random-physics", o->random_physics, "Draw gravity magnitude and viscosity per run (advection generalisation set)");
  cmd->add_option("--seed", o->seed, "Seed of --random-physics")->capture_default_str();
  cmd->add_option("--gravity-range", o->gravity_range, "LO,HI of |g| in m/s² for --random-physics")->delimiter(',')->expected(2);
  cmd->add_option("--viscosity-range", o->viscosity_range, "LO,HI of ν in m²/s for --random-physics")->delimiter(',')->expected(2);
  cmd->add_option("--repeat", o->repeat, "Runs per scene (with --random-physics)")->check(CLI::PositiveNumber)->capture_default_str();
  cmd->add_flag("--overwrite", o->overwrite, "Replace an existing dataset file");
  cmd->add_flag("-q,--quiet", o->quiet, "No progress output");
  cmd->callback([o] {
    const int rc = run_generate(*o);
    if (rc != 0) throw CLI::RuntimeError(rc);
  });
}

}  // namespace fgn::cli
