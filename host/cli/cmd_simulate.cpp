// `fgn simulate SCENE`: runs a scene and writes its trajectory (HDF5 + XDMF sidecar).
#include <csignal>
#include <cstdio>
#include <iostream>
#include <memory>
#include <sstream>
#include <string>

#include "cli/commands.hpp"
#include "cli/progress.hpp"
#include "fgn/backend.hpp"
#include "fgn/build_info.hpp"
#include "fgn/context.hpp"
#include "fgn/error.hpp"
#include "fgn/mps.hpp"
#include "fgn/scene.hpp"
#include "fgn/trajectory.hpp"

namespace fgn::cli {
namespace {

volatile std::sig_atomic_t interrupted = 0;
void on_interrupt(int) { interrupted = 1; }

struct SimulateOptions {
  std::string scene;
  std::string solver = "mps";
  std::string backend = "auto";
  std::string out;
  std::int64_t steps = -1;
  std::int64_t every = -1;
  double dt = -1;
  double cg_tolerance = -1;
  int cg_max_iterations = -1;
  bool overwrite = false;
  bool quiet = false;
  bool timing = false;
  bool compress = false;
  std::string log;
};

// "run.h5" -> "run_steps.csv": the per-step log written next to the trajectory.
std::string default_log(const std::string& trajectory) {
  const std::size_t dot = trajectory.rfind('.');
  const std::size_t slash = trajectory.find_last_of('/');
  const std::string base = (dot == std::string::npos || (slash != std::string::npos && dot < slash))
                               ? trajectory
                               : trajectory.substr(0, dot);
  return base + "_steps.csv";
}

std::string default_output(const Scene& scene) {
  if (!scene.output.path.empty()) return scene.output.path;
  return scene.name + ".h5";
}

void write_state(TrajectoryWriter& writer, const MpsSolver& solver) {
  const ParticleSet& ps = solver.particles();
  const std::size_t first = ps.fluid_begin(), n = ps.fluid_count();
  const auto x = ps.position.to_host(), u = ps.velocity.to_host();
  const auto p = ps.pressure.to_host(), nd = ps.number_density.to_host();
  const auto id = ps.id.to_host();
  writer.write_frame(solver.steps_taken(), solver.time(), Span<const Vec3>(x.data() + first, n),
                     Span<const Vec3>(u.data() + first, n), Span<const float>(p.data() + first, n),
                     Span<const float>(nd.data() + first, n), Span<const std::uint32_t>(id.data() + first, n));
}

int run_simulation(const SimulateOptions& o) {
  Scene scene = load_scene(o.scene);
  if (o.steps >= 0) scene.run.steps = o.steps;
  if (o.every > 0) scene.output.every = o.every;
  if (o.dt > 0) scene.physics.dt = static_cast<float>(o.dt);
  if (o.cg_tolerance > 0) scene.solver.mps.cg_tolerance = o.cg_tolerance;
  if (o.cg_max_iterations > 0) scene.solver.mps.cg_max_iterations = o.cg_max_iterations;
  const Backend backend = resolve_backend(o.backend);
  const std::string out = o.out.empty() ? default_output(scene) : o.out;

  const HostParticles initial = build_particles(scene);
  const ParticleCounts counts = initial.counts();
  Context ctx(backend);
  MpsSolver solver(ctx, scene, initial);
  solver.enable_timing(o.timing);

  TrajectoryMetadata meta;
  meta.scene = scene.name;
  meta.solver = o.solver;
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
    std::fprintf(stderr, "fgn simulate: %s (%s), %zu fluid + %zu wall + %zu dummy particles, %lld steps of %g s, %s on %s\n",
                 scene.name.c_str(), o.scene.c_str(), counts.fluid, counts.wall, counts.dummy,
                 static_cast<long long>(scene.run.steps), scene.physics.dt, o.solver.c_str(),
                 device_description(backend).c_str());
    std::fprintf(stderr, "  writing %s every %lld steps, a per-step log to %s\n", out.c_str(),
                 static_cast<long long>(scene.output.every), (o.log.empty() ? default_log(out) : o.log).c_str());
  }
  write_state(writer, solver);
  const std::string log_path = o.log.empty() ? default_log(out) : o.log;
  std::FILE* log = std::fopen(log_path.c_str(), "w");
  FGN_EXPECTS(log != nullptr, "cannot write the step log ", log_path);
  std::unique_ptr<std::FILE, int (*)(std::FILE*)> log_closer(log, &std::fclose);
  std::fprintf(log, "step,time_s,cg_iterations,cg_converged,cg_residual,cg_relative_residual,unknowns,max_speed,fluid,removed\n");

  interrupted = 0;
  auto previous = std::signal(SIGINT, on_interrupt);
  Progress progress("step", scene.run.steps, o.quiet);
  double iterations = 0, worst_residual = 0;
  int not_converged = 0;
  float max_speed = 0.f;
  int rc = 0;
  try {
    while (solver.steps_taken() < scene.run.steps) {
      solver.step();
      const MpsStepStats& st = solver.last_stats();
      iterations += st.cg_iterations;
      worst_residual = std::max(worst_residual, st.cg_relative_residual);
      if (!st.cg_converged) ++not_converged;
      max_speed = std::max(max_speed, st.max_speed);
      std::fprintf(log, "%lld,%.6f,%d,%d,%.6e,%.6e,%u,%.6g,%zu,%zu\n", static_cast<long long>(st.step), solver.time(),
                   st.cg_iterations, st.cg_converged ? 1 : 0, st.cg_residual, st.cg_relative_residual, st.unknowns,
                   st.max_speed, st.fluid, st.removed);
      const bool frame_due = st.step % scene.output.every == 0 || st.step == scene.run.steps;
      if (frame_due) write_state(writer, solver);
      std::ostringstream detail;
      detail << "t=" << solver.time() << " s, CG " << st.cg_iterations << " it, max|u| " << st.max_speed
             << " m/s, fluid " << st.fluid;
      if (st.removed > 0) detail << " (" << st.removed << " removed)";
      progress.update(st.step, detail.str());
      if (interrupted) {
        if (!frame_due) write_state(writer, solver);
        progress.finish();
        std::fprintf(stderr, "fgn simulate: interrupted at step %lld; %zu frames are in %s\n",
                     static_cast<long long>(st.step), writer.frames_written(), out.c_str());
        rc = 130;
        break;
      }
    }
  } catch (const SimulationError& e) {
    progress.finish();
    // The solver is back at the last good state: keep it as the trajectory's last frame.
    if (solver.steps_taken() % scene.output.every != 0) write_state(writer, solver);
    std::signal(SIGINT, previous);
    std::fprintf(stderr, "fgn simulate: %s\n  %zu frames (the last one the last good state, step %lld) are in %s\n",
                 e.what(), writer.frames_written(), static_cast<long long>(solver.steps_taken()), out.c_str());
    return 4;
  }
  std::signal(SIGINT, previous);
  progress.finish();
  writer.close();

  if (!o.quiet) {
    const double wall = progress.elapsed_s();
    const std::int64_t steps = solver.steps_taken();
    std::fprintf(stderr, "done: %lld steps in %.2f s (%.3f ms/step), %zu frames in %s\n", static_cast<long long>(steps),
                 wall, steps > 0 ? 1e3 * wall / static_cast<double>(steps) : 0.0, writer.frames_written(), out.c_str());
    std::fprintf(stderr, "  fluid %zu (removed %zu), max speed %.3f m/s, CG %.1f iterations/step (worst relative residual %.2e, %d steps at the iteration cap)\n",
                 solver.last_stats().fluid, solver.last_stats().removed, max_speed,
                 steps > 0 ? iterations / static_cast<double>(steps) : 0.0, worst_residual, not_converged);
    if (const StageTimer* t = solver.timer(); t && t->steps() > 0) {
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
  cmd->add_option("--solver", opts->solver, "Solver")->check(CLI::IsMember({"mps"}))->capture_default_str();
  cmd->add_option("--backend", opts->backend, "auto (GPU when present), cpu or cuda")
      ->check(CLI::IsMember({"auto", "cpu", "cuda"}))
      ->capture_default_str();
  cmd->add_option("-o,--out", opts->out, "Trajectory file (default: the scene's output.path, else <name>.h5)");
  cmd->add_option("--steps", opts->steps, "Number of time steps (default: the scene's run.steps)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--every", opts->every, "Write a frame every N steps (default: the scene's output.every)")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--dt", opts->dt, "Time step in s (default: the scene's physics.dt)")->check(CLI::PositiveNumber);
  cmd->add_option("--cg-tolerance", opts->cg_tolerance, "CG tolerance (default: the scene's)")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--cg-max-iterations", opts->cg_max_iterations, "CG iteration cap (default: the scene's)")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--log", opts->log, "Per-step CSV log (CG iterations and residual, unknowns, max speed; default: <out>_steps.csv)");
  cmd->add_flag("--overwrite", opts->overwrite, "Replace an existing trajectory file");
  cmd->add_flag("--compress", opts->compress, "Compress the trajectory (shuffle + deflate)");
  cmd->add_flag("--timing", opts->timing, "Report the time per step of each stage");
  cmd->add_flag("-q,--quiet", opts->quiet, "No progress output");
  cmd->callback([opts] {
    const int rc = run_simulation(*opts);
    if (rc != 0) throw CLI::RuntimeError(rc);
  });
}

}  // namespace fgn::cli
