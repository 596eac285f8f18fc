// `fgn simulate SCENE`: runs a scene with the FGN or the MPS solver and writes its trajectory (HDF5 +
// XDMF sidecar), a per-step CSV log and, at the end, a summary.
#include <csignal>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <memory>
#include <sstream>
#include <string>

#include "cli/commands.hpp"
#include "cli/output_file.hpp"
#include "cli/progress.hpp"
#include "fgn/backend.hpp"
#include "fgn/build_info.hpp"
#include "fgn/context.hpp"
#include "fgn/error.hpp"
#include "fgn/fgn_solver.hpp"
#include "fgn/mps.hpp"
#include "fgn/nn/model.hpp"
#include "fgn/scene.hpp"
#include "fgn/trajectory.hpp"

namespace fgn::cli {
namespace {

volatile std::sig_atomic_t interrupted = 0;
void on_interrupt(int) { interrupted = 1; }

struct SimulateOptions {
  std::string scene;
  std::string solver;  // empty: the scene's solver.type
  std::string model;
  std::string backend = "auto";
  std::string out, log;
  std::int64_t steps = -1;
  std::int64_t every = -1;
  double dt = -1;
  double cg_tolerance = -1;
  int cg_max_iterations = -1;
  bool overwrite = false, quiet = false, timing = false, compress = false, guard = false;
};

std::string default_output(const Scene& scene) {
  if (!scene.output.path.empty()) return scene.output.path;
  return scene.name + ".h5";
}

// "run.h5" -> "run_steps.csv": the per-step log written next to the trajectory.
std::string default_log(const std::string& trajectory) {
  const std::size_t dot = trajectory.rfind('.');
  const std::size_t slash = trajectory.find_last_of('/');
  const std::string base = (dot == std::string::npos || (slash != std::string::npos && dot < slash))
                               ? trajectory
                               : trajectory.substr(0, dot);
  return base + "_steps.csv";
}

// The shipped model: models/fgn_default.h5 of the source tree.
std::string default_model() { return std::string(source_dir()) + "/models/fgn_default.h5"; }

void write_state(TrajectoryWriter& writer, const ParticleSet& ps, std::int64_t step, double time) {
  const std::size_t first = ps.fluid_begin(), n = ps.fluid_count();
  const auto x = ps.position.to_host(), u = ps.velocity.to_host();
  const auto p = ps.pressure.to_host(), nd = ps.number_density.to_host();
  const auto id = ps.id.to_host();
  writer.write_frame(step, time, Span<const Vec3>(x.data() + first, n), Span<const Vec3>(u.data() + first, n),
                     Span<const float>(p.data() + first, n), Span<const float>(nd.data() + first, n),
                     Span<const std::uint32_t>(id.data() + first, n));
}

// What the loop needs of a solver; one adapter per solver.
struct Runner {
  virtual ~Runner() = default;
  virtual void step() = 0;
  virtual const ParticleSet& particles() const = 0;
  virtual std::int64_t steps_taken() const = 0;
  virtual double time() const = 0;
  virtual float max_speed() const = 0;
  virtual std::size_t fluid() const = 0;
  virtual std::size_t removed() const = 0;
  virtual const char* log_header() const = 0;
  virtual void log_row(std::FILE* f) const = 0;
  virtual std::string progress() const = 0;
  virtual std::string summary() const = 0;
  virtual const StageTimer* timer() const = 0;
  virtual std::uint32_t clamped() const = 0;
};

struct MpsRunner : Runner {
  MpsSolver s;
  double iterations = 0, worst = 0;
  int capped = 0;
  MpsRunner(Context& ctx, const Scene& scene, const HostParticles& initial, bool timing, bool guard)
      : s(ctx, scene, initial) {
    s.enable_timing(timing);
    s.set_guard(guard);
  }
  std::uint32_t clamped() const override { return s.last_stats().clamped; }
  void step() override {
    s.step();
    const MpsStepStats& st = s.last_stats();
    iterations += st.cg_iterations;
    worst = std::max(worst, st.cg_relative_residual);
    if (!st.cg_converged) ++capped;
  }
  const ParticleSet& particles() const override { return s.particles(); }
  std::int64_t steps_taken() const override { return s.steps_taken(); }
  double time() const override { return s.time(); }
  float max_speed() const override { return s.last_stats().max_speed; }
  std::size_t fluid() const override { return s.last_stats().fluid; }
  std::size_t removed() const override { return s.last_stats().removed; }
  const char* log_header() const override {
    return "step,time_s,cg_iterations,cg_converged,cg_residual,cg_relative_residual,unknowns,max_speed,fluid,removed,"
           "clamped";
  }
  void log_row(std::FILE* f) const override {
    const MpsStepStats& st = s.last_stats();
    std::fprintf(f, "%lld,%.6f,%d,%d,%.6e,%.6e,%u,%.6g,%zu,%zu,%u\n", static_cast<long long>(st.step), s.time(),
                 st.cg_iterations, st.cg_converged ? 1 : 0, st.cg_residual, st.cg_relative_residual, st.unknowns,
                 st.max_speed, st.fluid, st.removed, st.clamped);
  }
  std::string progress() const override {
    std::ostringstream d;
    d << "CG " << s.last_stats().cg_iterations << " it";
    return d.str();
  }
  std::string summary() const override {
    std::ostringstream d;
    const auto n = static_cast<double>(std::max<std::int64_t>(1, s.steps_taken()));
    d << "CG " << iterations / n << " iterations/step (worst relative residual " << worst << ", " << capped
      << " steps at the iteration cap)";
    return d.str();
  }
  const StageTimer* timer() const override { return s.timer(); }
};

struct FgnRunner : Runner {
  FgnSolver s;
  FgnRunner(Context& ctx, const Scene& scene, const HostParticles& initial, const nn::FgnModel& m,
            const std::string& path, bool timing, bool guard)
      : s(ctx, scene, initial, m, path) {
    s.enable_timing(timing);
    s.set_guard(guard);
  }
  std::uint32_t clamped() const override { return s.last_stats().clamped; }
  void step() override { s.step(); }
  const ParticleSet& particles() const override { return s.particles(); }
  std::int64_t steps_taken() const override { return s.steps_taken(); }
  double time() const override { return s.time(); }
  float max_speed() const override { return s.last_stats().max_speed; }
  std::size_t fluid() const override { return s.last_stats().fluid; }
  std::size_t removed() const override { return s.last_stats().removed; }
  const char* log_header() const override {
    return "step,time_s,collision_pairs,pressure_nodes,max_speed,fluid,removed,clamped";
  }
  void log_row(std::FILE* f) const override {
    const FgnStepStats& st = s.last_stats();
    std::fprintf(f, "%lld,%.6f,%u,%u,%.6g,%zu,%zu,%u\n", static_cast<long long>(st.step), s.time(), st.collision_pairs,
                 st.pressure_nodes, st.max_speed, st.fluid, st.removed, st.clamped);
  }
  std::string progress() const override {
    std::ostringstream d;
    d << s.last_stats().collision_pairs << " close pairs";
    return d.str();
  }
  std::string summary() const override { return "FGN"; }
  const StageTimer* timer() const override { return s.timer(); }
};

int run_simulation(const SimulateOptions& o) {
  Scene scene = load_scene(o.scene);
  if (o.steps >= 0) scene.run.steps = o.steps;
  if (o.every > 0) scene.output.every = o.every;
  if (o.dt > 0) scene.physics.dt = static_cast<float>(o.dt);
  if (o.cg_tolerance > 0) scene.solver.mps.cg_tolerance = o.cg_tolerance;
  if (o.cg_max_iterations > 0) scene.solver.mps.cg_max_iterations = o.cg_max_iterations;
  const std::string solver =
      !o.solver.empty() ? o.solver : (scene.solver.type == SolverSettings::Type::fgn ? "fgn" : "mps");
  const Backend backend = resolve_backend(o.backend);
  const std::string out = o.out.empty() ? default_output(scene) : o.out;
  const std::string log_path = o.log.empty() ? default_log(out) : o.log;

  const HostParticles initial = build_particles(scene);
  const ParticleCounts counts = initial.counts();
  Context ctx(backend);
  std::unique_ptr<Runner> run;
  std::string model_path;
  if (solver == "fgn") {
    model_path = !o.model.empty() ? o.model : !scene.solver.fgn.model.empty() ? scene.solver.fgn.model : default_model();
    FGN_EXPECTS(std::ifstream(model_path).good(), "model file ", model_path,
                " not found (train one with fgn train, or pass --model)");
    run = std::make_unique<FgnRunner>(ctx, scene, initial, nn::load_model(model_path), model_path, o.timing, o.guard);
  } else {
    run = std::make_unique<MpsRunner>(ctx, scene, initial, o.timing, o.guard);
  }

  TrajectoryMetadata meta;
  meta.scene = scene.name;
  meta.solver = solver;
  meta.backend = to_string(backend);
  meta.git_commit = git_commit();
  meta.l0 = scene.physics.l0;
  meta.dt = scene.physics.dt;
  meta.density = scene.physics.density;
  meta.viscosity = scene.physics.viscosity;
  meta.gravity = scene.physics.gravity;
  TrajectoryWriterOptions wopt;
  wopt.overwrite = o.overwrite;
  wopt.compress = o.compress;
  TrajectoryWriter writer(out, meta, initial, wopt);

  if (!o.quiet) {
    std::fprintf(stderr, "fgn simulate: %s (%s), %zu fluid + %zu wall + %zu dummy particles, %lld steps of %g s, %s%s%s on %s\n",
                 scene.name.c_str(), o.scene.c_str(), counts.fluid, counts.wall, counts.dummy,
                 static_cast<long long>(scene.run.steps), scene.physics.dt, solver.c_str(),
                 model_path.empty() ? "" : " with ", model_path.c_str(), device_description(backend).c_str());
    std::fprintf(stderr, "  writing %s every %lld steps, a per-step log to %s\n", out.c_str(),
                 static_cast<long long>(scene.output.every), log_path.c_str());
  }
  write_state(writer, run->particles(), 0, 0.0);
  const OutputFile log_file = open_output(log_path, "the step log");
  std::FILE* log = log_file.get();
  std::fprintf(log, "%s\n", run->log_header());

  interrupted = 0;
  auto previous = std::signal(SIGINT, on_interrupt);
  Progress progress("step", scene.run.steps, o.quiet);
  float max_speed = 0.f;
  std::uint64_t clamped = 0;
  std::int64_t clamped_steps = 0;
  int rc = 0;
  try {
    while (run->steps_taken() < scene.run.steps) {
      run->step();
      const std::int64_t step = run->steps_taken();
      max_speed = std::max(max_speed, run->max_speed());
      if (run->clamped() > 0) {
        if (clamped == 0)
          std::fprintf(stderr, "\nfgn simulate: guard: step %lld left %u particles faster than solver.max_speed = %g m/s;"
                               " slowed to it (counted in the step log's clamped column)\n",
                       static_cast<long long>(step), run->clamped(), scene.solver.max_speed);
        clamped += run->clamped();
        ++clamped_steps;
      }
      run->log_row(log);
      const bool frame_due = step % scene.output.every == 0 || step == scene.run.steps;
      if (frame_due) write_state(writer, run->particles(), step, run->time());
      std::ostringstream detail;
      detail << "t=" << run->time() << " s, " << run->progress() << ", max|u| " << run->max_speed() << " m/s, fluid "
             << run->fluid();
      if (run->removed() > 0) detail << " (" << run->removed() << " removed)";
      progress.update(step, detail.str());
      if (interrupted) {
        if (!frame_due) write_state(writer, run->particles(), step, run->time());
        progress.finish();
        std::fprintf(stderr, "fgn simulate: interrupted at step %lld; %zu frames are in %s\n",
                     static_cast<long long>(step), writer.frames_written(), out.c_str());
        rc = 130;
        break;
      }
    }
  } catch (const SimulationError& e) {
    progress.finish();
    // The solver is back at the last good state: keep it as the trajectory's last frame.
    if (run->steps_taken() % scene.output.every != 0)
      write_state(writer, run->particles(), run->steps_taken(), run->time());
    std::signal(SIGINT, previous);
    std::fprintf(stderr, "fgn simulate: %s\n  %zu frames (the last one the last good state, step %lld) are in %s\n",
                 e.what(), writer.frames_written(), static_cast<long long>(run->steps_taken()), out.c_str());
    return 4;
  }
  std::signal(SIGINT, previous);
  progress.finish();
  writer.close();

  if (!o.quiet) {
    const double wall = progress.elapsed_s();
    const std::int64_t steps = run->steps_taken();
    std::fprintf(stderr, "done: %lld steps in %.2f s (%.3f ms/step), %zu frames in %s\n", static_cast<long long>(steps),
                 wall, steps > 0 ? 1e3 * wall / static_cast<double>(steps) : 0.0, writer.frames_written(), out.c_str());
    std::fprintf(stderr, "  fluid %zu (removed %zu), max speed %.3f m/s; %s\n", run->fluid(), run->removed(), max_speed,
                 run->summary().c_str());
    if (o.guard)
      std::fprintf(stderr, "  guard: %llu particle velocities slowed to %g m/s in %lld steps\n",
                   static_cast<unsigned long long>(clamped), scene.solver.max_speed, static_cast<long long>(clamped_steps));
    if (const StageTimer* t = run->timer(); t && t->steps() > 0) {
      std::fprintf(stderr, "  time per step by stage (ms):");
      for (int k = 0; k < t->num_stages(); ++k)
        std::fprintf(stderr, " %s %.3f", t->stage_name(k).c_str(), t->total_ms(k) / static_cast<double>(t->steps()));
      std::fprintf(stderr, "\n");
    }
  }
  return rc;
}

}  // namespace

void add_simulate_command(CLI::App& app) {
  auto opts = std::make_shared<SimulateOptions>();
  auto* cmd = app.add_subcommand("simulate", "Run a scene and write its trajectory (HDF5 + XDMF)");
  cmd->add_option("scene", opts->scene, "Scene file (JSON)")->required()->check(CLI::ExistingFile);
  cmd->add_option("--solver", opts->solver, "fgn (the learned simulator) or mps (default: the scene's solver.type)")
      ->check(CLI::IsMember({"fgn", "mps"}));
  cmd->add_option("--model", opts->model, "FGN model file (default: the scene's solver.fgn.model, else models/fgn_default.h5)");
  cmd->add_option("--backend", opts->backend, "auto (GPU when present), cpu or cuda")
      ->check(CLI::IsMember({"auto", "cpu", "cuda"}))
      ->capture_default_str();
  cmd->add_option("-o,--out", opts->out, "Trajectory file (default: the scene's output.path, else <name>.h5)");
  cmd->add_option("--steps", opts->steps, "Number of time steps (default: the scene's run.steps)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--every", opts->every, "Write a frame every N steps (default: the scene's output.every)")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--dt", opts->dt, "Time step in s (default: the scene's physics.dt)")->check(CLI::PositiveNumber);
  cmd->add_option("--cg-tolerance", opts->cg_tolerance, "MPS: CG tolerance (default: the scene's)")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--cg-max-iterations", opts->cg_max_iterations, "MPS: CG iteration cap (default: the scene's)")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--log", opts->log, "Per-step CSV log (default: <out>_steps.csv)");
  cmd->add_flag("--overwrite", opts->overwrite, "Replace an existing trajectory file");
  cmd->add_flag("--compress", opts->compress, "Compress the trajectory (shuffle + deflate)");
  cmd->add_flag("--timing", opts->timing, "Report the time per step of each stage");
  cmd->add_flag("--guard", opts->guard,
                "Slow particles faster than solver.max_speed to it (reported) instead of stopping the run");
  cmd->add_flag("-q,--quiet", opts->quiet, "No progress output");
  cmd->callback([opts] {
    const int rc = run_simulation(*opts);
    if (rc != 0) throw CLI::RuntimeError(rc);
  });
}

}  // namespace fgn::cli
