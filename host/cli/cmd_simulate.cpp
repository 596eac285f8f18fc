// `fgn simulate SCENE`: runs a scene with the FGN or the MPS solver and writes its trajectory (HDF5 +
// XDMF sidecar), a per-step CSV log and, at the end, a summary. With --checkpoint-every it also
// keeps a checkpoint of the solver state next to the trajectory, from which --resume continues a
// run that was stopped or killed: same trajectory, same step log, the same steps bit for bit.
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iostream>
#include <memory>
#include <sstream>
#include <string>
#include <utility>

#include "cli/commands.hpp"
#include "cli/output_file.hpp"
#include "cli/progress.hpp"
#include "fgn/backend.hpp"
#include "fgn/build_info.hpp"
#include "fgn/checkpoint.hpp"
#include "fgn/context.hpp"
#include "fgn/distributed.hpp"
#include "fgn/distributed_fgn.hpp"
#include "fgn/distributed_mps.hpp"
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
  std::string resume;  // trajectory to continue from its checkpoint
  std::int64_t steps = -1;
  std::int64_t checkpoint_every = 0;
  std::int64_t every = -1;
  double dt = -1;
  double cg_tolerance = -1;
  int cg_max_iterations = -1;
  bool overwrite = false, quiet = false, timing = false, compress = false, guard = false;
  bool fused = false;  // FGN on the GPU: the fused inference kernels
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

// A frame of the run; with moving boundaries the boundary's positions too.
void write_state(TrajectoryWriter& writer, const ParticleSet& ps, std::int64_t step, double time, bool moving) {
  const std::size_t first = ps.fluid_begin(), n = ps.fluid_count();
  const auto x = ps.position.to_host(), u = ps.velocity.to_host();
  const auto p = ps.pressure.to_host(), nd = ps.number_density.to_host();
  const auto id = ps.id.to_host();
  writer.write_frame(step, time, Span<const Vec3>(x.data() + first, n), Span<const Vec3>(u.data() + first, n),
                     Span<const float>(p.data() + first, n), Span<const float>(nd.data() + first, n),
                     Span<const std::uint32_t>(id.data() + first, n),
                     moving ? Span<const Vec3>(x.data(), ps.boundary_count()) : Span<const Vec3>());
}

// Fluid particles the solvers put back from inside the container's walls (detail::ContainOp): said
// when it first happens, counted for the summary.
struct ContainedCount {
  std::uint64_t particles = 0;
  std::int64_t steps = 0;
  void add(std::int64_t step, std::uint64_t n, bool say) {
    if (n == 0) return;
    if (particles == 0 && say)
      std::fprintf(stderr,
                   "\nfgn simulate: step %lld found %llu fluid particle%s inside the container's walls, put back on the "
                   "wall's face (counted in the step log's contained column)\n",
                   static_cast<long long>(step), static_cast<unsigned long long>(n), n == 1 ? "" : "s");
    particles += n;
    ++steps;
  }
  void summary() const {
    if (particles > 0)
      std::fprintf(stderr, "  walls: %llu particle%s put back from inside the container's walls in %lld step%s\n",
                   static_cast<unsigned long long>(particles), particles == 1 ? "" : "s", static_cast<long long>(steps),
                   steps == 1 ? "" : "s");
  }
};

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
  virtual std::uint32_t contained() const = 0;
  virtual SolverState state() const = 0;
};

// The accessors that both solvers answer alike.
template <class Solver>
struct SolverRunner : Runner {
  Solver s;
  template <class... Args>
  SolverRunner(bool timing, bool guard, Args&&... args) : s(std::forward<Args>(args)...) {
    s.enable_timing(timing);
    s.set_guard(guard);
  }
  SolverState state() const override { return s.state(); }
  std::uint32_t clamped() const override { return s.last_stats().clamped; }
  std::uint32_t contained() const override { return s.last_stats().contained; }
  const ParticleSet& particles() const override { return s.particles(); }
  std::int64_t steps_taken() const override { return s.steps_taken(); }
  double time() const override { return s.time(); }
  float max_speed() const override { return s.last_stats().max_speed; }
  std::size_t fluid() const override { return s.last_stats().fluid; }
  std::size_t removed() const override { return s.last_stats().removed; }
  const StageTimer* timer() const override { return s.timer(); }
};

struct MpsRunner : SolverRunner<MpsSolver> {
  double iterations = 0, worst = 0;
  int capped = 0;
  std::int64_t taken = 0;  // steps of this run (a resumed run counts from its checkpoint)
  using SolverRunner::SolverRunner;
  void step() override {
    s.step();
    const MpsStepStats& st = s.last_stats();
    iterations += st.cg_iterations;
    ++taken;
    worst = std::max(worst, st.cg_relative_residual);
    if (!st.cg_converged) ++capped;
  }
  const char* log_header() const override {
    return "step,time_s,cg_iterations,cg_converged,cg_residual,cg_relative_residual,unknowns,max_speed,fluid,removed,"
           "clamped,contained,emitted,drained";
  }
  void log_row(std::FILE* f) const override {
    const MpsStepStats& st = s.last_stats();
    std::fprintf(f, "%lld,%.6f,%d,%d,%.6e,%.6e,%u,%.6g,%zu,%zu,%u,%u,%zu,%zu\n", static_cast<long long>(st.step),
                 s.time(), st.cg_iterations, st.cg_converged ? 1 : 0, st.cg_residual, st.cg_relative_residual,
                 st.unknowns, st.max_speed, st.fluid, st.removed, st.clamped, st.contained, st.emitted, st.drained);
  }
  std::string progress() const override {
    std::ostringstream d;
    d << "CG " << s.last_stats().cg_iterations << " it";
    return d.str();
  }
  std::string summary() const override {
    std::ostringstream d;
    const auto n = static_cast<double>(std::max<std::int64_t>(1, taken));
    d << "CG " << iterations / n << " iterations/step (worst relative residual " << worst << ", " << capped
      << " steps at the iteration cap)";
    return d.str();
  }
};

struct FgnRunner : SolverRunner<FgnSolver> {
  using SolverRunner::SolverRunner;
  void step() override { s.step(); }
  const char* log_header() const override {
    return "step,time_s,collision_pairs,pressure_nodes,max_speed,fluid,removed,clamped,contained,emitted,drained";
  }
  void log_row(std::FILE* f) const override {
    const FgnStepStats& st = s.last_stats();
    std::fprintf(f, "%lld,%.6f,%u,%u,%.6g,%zu,%zu,%u,%u,%zu,%zu\n", static_cast<long long>(st.step), s.time(),
                 st.collision_pairs, st.pressure_nodes, st.max_speed, st.fluid, st.removed, st.clamped, st.contained,
                 st.emitted, st.drained);
  }
  std::string progress() const override {
    std::ostringstream d;
    d << s.last_stats().collision_pairs << " close pairs";
    return d.str();
  }
  std::string summary() const override { return s.fused_inference() ? "FGN, fused inference" : "FGN"; }
};

std::string read_text(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  FGN_EXPECTS(in.good(), "cannot read ", path);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// The step log of a resumed run: the rows up to `last_step` kept (later ones are simulated again, and
// an unfinished last line is dropped), replaced atomically, then opened for appending.
OutputFile continue_log(const std::string& path, std::int64_t last_step, const char* header) {
  std::string kept = std::string(header) + "\n";
  std::error_code ec;
  if (std::filesystem::exists(path, ec)) {
    const std::string text = read_text(path);
    std::size_t begin = text.find('\n');
    while (begin != std::string::npos && begin + 1 < text.size()) {
      const std::size_t end = text.find('\n', begin + 1);
      if (end == std::string::npos) break;  // no newline: the row a kill interrupted
      const std::string line = text.substr(begin + 1, end - begin - 1);
      char* stop = nullptr;
      const long long step = std::strtoll(line.c_str(), &stop, 10);
      if (stop == line.c_str() || *stop != ',' || step > last_step) break;
      kept += line + "\n";
      begin = end;
    }
  }
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    out << kept;
    out.close();
    FGN_EXPECTS(out.good(), "cannot write the step log ", tmp);
  }
  std::filesystem::rename(tmp, path, ec);
  FGN_EXPECTS(!ec, "cannot replace the step log ", path, ": ", ec.message());
  OutputFile f(std::fopen(path.c_str(), "a"));
  FGN_EXPECTS(f != nullptr, "cannot append to the step log ", path);
  return f;
}

// The trajectory's description of a run, and the writer's options.
TrajectoryMetadata run_metadata(const Scene& scene, const std::string& solver, const std::string& backend) {
  TrajectoryMetadata meta;
  meta.scene = scene.name;
  meta.solver = solver;
  meta.backend = backend;
  meta.git_commit = git_commit();
  meta.l0 = scene.physics.l0;
  meta.dt = scene.physics.dt;
  meta.density = scene.physics.density;
  meta.viscosity = scene.physics.viscosity;
  meta.gravity = scene.physics.gravity;
  return meta;
}
TrajectoryWriterOptions writer_options(const SimulateOptions& o, const Scene& scene) {
  TrajectoryWriterOptions w;
  w.overwrite = o.overwrite;
  w.compress = o.compress;
  w.moving_boundary = has_moving_boundaries(scene);
  return w;
}

// Runs `f` on rank 0 and tells every rank whether it failed: an error there (an existing file, a
// full disk) then stops all ranks together instead of leaving them waiting.
template <class F>
void on_root(const dist::Communicator& comm, F&& f) {
  std::string error;
  if (comm.rank() == 0) {
    try {
      f();
    } catch (const std::exception& e) {
      error = e.what();
    }
  }
  if (comm.sum(static_cast<std::uint64_t>(error.empty() ? 0 : 1)) > 0)
    throw Error(comm.rank() == 0 ? error : "rank 0 failed (its message says why)");
}

// What the loop of a distributed run needs of its solver.
struct DistributedRun {
  std::function<void()> step;
  std::function<std::int64_t()> steps_taken;
  std::function<double()> time;
  std::function<std::vector<dist::Particle>()> gather;
  std::function<SolverState()> state;
  std::function<const dist::StepStats&()> stats;
  std::function<const HostParticles&()> boundary;  // the scene's boundary at the run's time, every rank
  // The solver's own columns of the step log (after step and time, before the fluid's; with their
  // header, which ends in a comma) and of the progress line.
  std::function<std::string()> solver_columns, solver_detail;
  std::string solver_header;

  std::string log_header() const {
    return "step,time_s," + solver_header + "max_speed,fluid,removed,clamped,contained,emitted,drained,rebalances";
  }
  std::string log_row() const {
    const dist::StepStats& st = stats();
    return detail::concat(st.step, ",", time(), ",", solver_columns(), st.max_speed, ",", st.fluid, ",", st.removed, ",",
                          st.clamped, ",", st.contained, ",", st.emitted, ",", st.drained, ",", st.rebalances);
  }
  std::string progress_detail() const {
    return detail::concat(solver_detail(), "max|u| ", stats().max_speed, " m/s, fluid ", stats().fluid);
  }
};

// Where a distributed run writes, and what its checkpoints must match.
struct DistributedFiles {
  std::string out, log, checkpoint;
  CheckpointRun identity;
  std::string scene_text;
};

// The run over the ranks of mpirun (docs/distributed.md): the distributed MPS or FGN solver, rank 0
// writing the trajectory (every rank's fluid, by id), the step log and the checkpoints.
int run_distributed(const SimulateOptions& o, const Scene& scene, const std::string& solver,
                    const std::string& model_path, Backend backend, const dist::Communicator& comm,
                    const DistributedFiles& files, const Checkpoint* resumed) {
  const std::string& out = files.out;
  const std::string& log_path = files.log;
  std::unique_ptr<DistributedMpsSolver> mps;
  std::unique_ptr<DistributedFgnSolver> fgn;
  DistributedRun run;
  if (solver == "fgn") {
    const nn::FgnModel model = nn::load_model(model_path);
    fgn = resumed ? std::make_unique<DistributedFgnSolver>(comm, scene, resumed->state, model, model_path, backend)
                  : std::make_unique<DistributedFgnSolver>(comm, scene, model, model_path, backend);
    DistributedFgnSolver* f = fgn.get();
    f->set_guard(o.guard);
    run = {[f] { f->step(); }, [f] { return f->steps_taken(); }, [f] { return f->time(); },
           [f] { return f->gather_fluid(); }, [f] { return f->state(); },
           [f]() -> const dist::StepStats& { return f->last_stats(); },
           [f]() -> const HostParticles& { return f->boundary(); }, [] { return std::string(); }, [] { return std::string(); }, ""};
  } else {
    mps = resumed ? std::make_unique<DistributedMpsSolver>(comm, scene, resumed->state, backend)
                  : std::make_unique<DistributedMpsSolver>(comm, scene, backend);
    DistributedMpsSolver* m = mps.get();
    m->set_guard(o.guard);
    run = {[m] { m->step(); }, [m] { return m->steps_taken(); }, [m] { return m->time(); },
           [m] { return m->gather_fluid(); }, [m] { return m->state(); },
           [m]() -> const dist::StepStats& { return m->last_stats(); },
           [m]() -> const HostParticles& { return m->boundary(); },
           [m] {
             const DistributedMpsStats& st = m->last_stats();
             return detail::concat(st.cg_iterations, ",", st.cg_converged ? 1 : 0, ",", st.cg_relative_residual, ",");
           },
           [m] { return detail::concat("CG ", m->last_stats().cg_iterations, " it, "); },
           "cg_iterations,cg_converged,cg_relative_residual,"};
  }
  const HostParticles initial = build_particles(scene);  // the boundary the file stores
  std::unique_ptr<TrajectoryWriter> writer;
  OutputFile log;
  on_root(comm, [&] {
    const TrajectoryMetadata meta =
        run_metadata(scene, solver, detail::concat(to_string(backend), ", ", comm.size(), " MPI ranks"));
    const TrajectoryWriterOptions wopt = writer_options(o, scene);
    if (resumed) {
      writer = std::make_unique<TrajectoryWriter>(TrajectoryWriter::reopen(out, resumed->state.step, wopt));
      log = continue_log(log_path, resumed->state.step, run.log_header().c_str());
    } else {
      writer = std::make_unique<TrajectoryWriter>(out, meta, initial, wopt);
      std::error_code ec;
      std::filesystem::remove(files.checkpoint, ec);  // it belonged to the trajectory just replaced
      log = open_output(log_path, "the step log");
      std::fprintf(log.get(), "%s\n", run.log_header().c_str());
    }
  });
  std::int64_t checkpointed = resumed ? resumed->state.step : -1;
  const auto save_checkpoint = [&] {
    if (o.checkpoint_every <= 0 || run.steps_taken() == checkpointed) return;
    Checkpoint ck;
    ck.run = files.identity;
    ck.state = run.state();  // collective; every particle on rank 0
    ck.scene_text = files.scene_text;
    on_root(comm, [&] {
      std::fflush(log.get());
      write_checkpoint(files.checkpoint, ck);
    });
    checkpointed = run.steps_taken();
  };
  const auto frame = [&] {
    const std::vector<dist::Particle> all = run.gather();
    on_root(comm, [&] {
      std::vector<Vec3> x, u;
      std::vector<float> p, n;
      std::vector<std::uint32_t> id;
      for (const dist::Particle& q : all) {
        x.push_back(q.x);
        u.push_back(q.u);
        p.push_back(q.pressure);
        n.push_back(q.number_density);
        id.push_back(q.id);
      }
      const std::vector<Vec3>& walls = run.boundary().position;
      writer->write_frame(run.steps_taken(), run.time(), {x.data(), x.size()}, {u.data(), u.size()}, {p.data(), p.size()},
                          {n.data(), n.size()}, {id.data(), id.size()},
                          has_moving_boundaries(scene) ? Span<const Vec3>(walls.data(), walls.size()) : Span<const Vec3>());
    });
  };
  if (!o.quiet && comm.rank() == 0)
    std::fprintf(stderr, "fgn simulate: %s (%s) on %d MPI ranks (%s), %s, %lld steps of %g s, writing %s\n",
                 scene.name.c_str(), o.scene.c_str(), comm.size(), to_string(backend), solver.c_str(),
                 static_cast<long long>(scene.run.steps), scene.physics.dt, out.c_str());
  if (!resumed) frame();
  interrupted = 0;
  auto previous = std::signal(SIGINT, on_interrupt);
  Progress progress("step", scene.run.steps, o.quiet || comm.rank() != 0, run.steps_taken());
  std::uint64_t clamped = 0;
  std::int64_t clamped_steps = 0;
  ContainedCount contained;
  int rc = 0;
  try {
    while (run.steps_taken() < scene.run.steps) {
      run.step();
      const std::int64_t step = run.steps_taken();
      if (comm.rank() == 0) std::fprintf(log.get(), "%s\n", run.log_row().c_str());
      contained.add(step, run.stats().contained, !o.quiet && comm.rank() == 0);
      if (const std::uint64_t c = run.stats().clamped; c > 0) {
        if (clamped == 0 && comm.rank() == 0)
          std::fprintf(stderr, "\nfgn simulate: guard: step %lld left %llu particles faster than solver.max_speed = %g m/s;"
                               " slowed to it (counted in the step log's clamped column)\n",
                       static_cast<long long>(step), static_cast<unsigned long long>(c), scene.solver.max_speed);
        clamped += c;
        ++clamped_steps;
      }
      // Every rank stops at the same step when any was interrupted.
      const bool stop = comm.max(interrupted ? 1.0 : 0.0) > 0;
      if (step % scene.output.every == 0 || step == scene.run.steps || stop) frame();
      if (o.checkpoint_every > 0 && (step % o.checkpoint_every == 0 || step == scene.run.steps || stop)) save_checkpoint();
      progress.update(step, detail::concat("t=", run.time(), " s, ", run.progress_detail()));
      if (stop) {
        progress.finish();
        if (comm.rank() == 0) std::fprintf(stderr, "fgn simulate: interrupted at step %lld\n", static_cast<long long>(step));
        rc = 130;
        break;
      }
    }
  } catch (const SimulationError& e) {
    progress.finish();
    if (run.steps_taken() % scene.output.every != 0) frame();
    if (comm.rank() == 0) std::fprintf(stderr, "fgn simulate: %s\n  the last good state is the trajectory's last frame\n", e.what());
    rc = 4;
  }
  std::signal(SIGINT, previous);
  progress.finish();
  if (rc == 0) save_checkpoint();  // a run with nothing left to do still ends with one
  if (!o.quiet && comm.rank() == 0 && rc == 0) {
    std::fprintf(stderr, "done: %lld steps in %.2f s on %d ranks, %zu frames in %s\n",
                 static_cast<long long>(run.steps_taken()), progress.elapsed_s(), comm.size(), writer->frames_written(),
                 out.c_str());
    if (o.guard)
      std::fprintf(stderr, "  guard: %llu particle velocities slowed to %g m/s in %lld steps\n",
                   static_cast<unsigned long long>(clamped), scene.solver.max_speed, static_cast<long long>(clamped_steps));
    contained.summary();
  }
  return rc;
}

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
  const dist::Communicator comm = dist::Communicator::world();
  const bool resuming = !o.resume.empty();
  FGN_EXPECTS(!resuming || o.out.empty() || o.out == o.resume, "--resume ", o.resume, " and -o ", o.out,
              " name different trajectories (a resumed run continues the one --resume names)");
  FGN_EXPECTS(!resuming || !o.overwrite, "--resume continues ", o.resume, "; it cannot be combined with --overwrite");
  const std::string out = resuming ? o.resume : o.out.empty() ? default_output(scene) : o.out;
  const std::string log_path = o.log.empty() ? default_log(out) : o.log;
  const std::string ckpt_path = checkpoint_path(out);
  FGN_EXPECTS(!o.fused || solver == "fgn", "--fused is an option of the FGN solver (--solver fgn), not of ", solver);
  FGN_EXPECTS(!o.fused || comm.size() == 1, "--fused is not available for runs over several MPI ranks");
  std::string model_path;
  if (solver == "fgn") {
    model_path = !o.model.empty() ? o.model : !scene.solver.fgn.model.empty() ? scene.solver.fgn.model : default_model();
    FGN_EXPECTS(std::ifstream(model_path).good(), "model file ", model_path,
                " not found (train one with fgn train, or pass --model)");
  }

  // What a run continued from a checkpoint must match.
  CheckpointRun identity;
  std::string scene_text;
  if (resuming || o.checkpoint_every > 0) {
    identity.solver = solver;
    identity.backend = to_string(backend);
    identity.scene_file = o.scene;
    std::vector<std::string> scene_files{o.scene};
    if (scene.particles_file) scene_files.push_back(*scene.particles_file);
    for (const FluidBlock& f : scene.fluid)
      if (f.shape == FluidBlock::Shape::mesh) scene_files.push_back(f.mesh.file);
    for (const Obstacle& ob : scene.obstacles)
      if (ob.shape == Obstacle::Shape::mesh) scene_files.push_back(ob.mesh.file);
    identity.scene_hash = file_content_hash(scene_files);
    identity.model_file = model_path;
    if (!model_path.empty()) identity.model_hash = file_content_hash({model_path});
    identity.dt = scene.physics.dt;
    identity.cg_tolerance = scene.solver.mps.cg_tolerance;
    identity.cg_max_iterations = scene.solver.mps.cg_max_iterations;
    identity.guard = o.guard;
    scene_text = read_text(o.scene);
  }
  Checkpoint resumed;
  if (resuming) {
    std::error_code ec;
    FGN_EXPECTS(std::filesystem::exists(out, ec), "--resume ", out, ": no such trajectory");
    FGN_EXPECTS(std::filesystem::exists(ckpt_path, ec), ckpt_path, ": no checkpoint to resume ", out,
                " from (runs write one with --checkpoint-every N)");
    resumed = read_checkpoint(ckpt_path);
    const std::vector<std::string> differences = checkpoint_mismatches(resumed.run, identity);
    if (!differences.empty()) {
      std::string what;
      for (const std::string& d : differences) what += "\n  " + d;
      throw Error(ckpt_path + ": the checkpoint does not match this run (run it with the options it was started with):" +
                  what);
    }
    FGN_EXPECTS(resumed.state.step <= scene.run.steps, ckpt_path, ": the checkpoint is at step ", resumed.state.step,
                ", beyond the run's last step ", scene.run.steps, " (--steps or the scene's run.steps)");
  }
  if (comm.size() > 1) {
    const DistributedFiles files{out, log_path, ckpt_path, identity, scene_text};
    return run_distributed(o, scene, solver, model_path, backend, comm, files, resuming ? &resumed : nullptr);
  }

  // A resumed run needs no initial lattice: its state and constants are the checkpoint's.
  const HostParticles initial = resuming ? HostParticles{} : build_particles(scene);
  const ParticleCounts counts = resuming ? resumed.state.particles.counts() : initial.counts();
  if (!o.quiet)
    for (const std::string& w : thin_wall_warnings(scene)) std::fprintf(stderr, "fgn simulate: warning: %s\n", w.c_str());
  Context ctx(backend);
  std::unique_ptr<Runner> run;
  if (solver == "fgn") {
    const nn::FgnModel model = nn::load_model(model_path);
    auto fgn = resuming ? std::make_unique<FgnRunner>(o.timing, o.guard, ctx, scene, resumed.state, model, model_path)
                        : std::make_unique<FgnRunner>(o.timing, o.guard, ctx, scene, initial, model, model_path);
    if (o.fused) {
      fgn->s.set_fused_inference(true);
      if (!fgn->s.fused_inference() && !o.quiet)
        std::fprintf(stderr, "fgn simulate: --fused: %s\n",
                     ctx.is_cuda() ? "the model's networks have no fused kernels; they run layer by layer"
                                   : "the fused kernels are the GPU's; the CPU streams its node networks anyway");
    }
    if (fgn->s.fused_for_memory() && !o.quiet)
      std::fprintf(stderr,
                   "fgn simulate: the layer-by-layer inference does not fit the GPU's free memory; the node networks "
                   "run through the fused kernels (as with --fused)\n");
    run = std::move(fgn);
  } else if (resuming) {
    run = std::make_unique<MpsRunner>(o.timing, o.guard, ctx, scene, resumed.state);
  } else {
    run = std::make_unique<MpsRunner>(o.timing, o.guard, ctx, scene, initial);
  }

  const TrajectoryMetadata meta = run_metadata(scene, solver, to_string(backend));
  const TrajectoryWriterOptions wopt = writer_options(o, scene);
  const bool moving = wopt.moving_boundary;
  TrajectoryWriter writer = resuming ? TrajectoryWriter::reopen(out, resumed.state.step, wopt)
                                     : TrajectoryWriter(out, meta, initial, wopt);
  // A checkpoint left next to a trajectory just replaced (or removed) belongs to another run: resuming
  // this one from it would mix the two.
  if (!resuming) {
    std::error_code ec;
    std::filesystem::remove(ckpt_path, ec);
  }

  if (!o.quiet) {
    std::fprintf(stderr, "fgn simulate: %s (%s), %zu fluid + %zu wall + %zu dummy particles, %lld steps of %g s, %s%s%s on %s\n",
                 scene.name.c_str(), o.scene.c_str(), counts.fluid, counts.wall, counts.dummy,
                 static_cast<long long>(scene.run.steps), scene.physics.dt, solver.c_str(),
                 model_path.empty() ? "" : " with ", model_path.c_str(), device_description(backend).c_str());
    std::fprintf(stderr, "  writing %s every %lld steps, a per-step log to %s\n", out.c_str(),
                 static_cast<long long>(scene.output.every), log_path.c_str());
    if (o.checkpoint_every > 0)
      std::fprintf(stderr, "  a checkpoint every %lld steps to %s\n", static_cast<long long>(o.checkpoint_every),
                   ckpt_path.c_str());
    if (resuming)
      std::fprintf(stderr, "  resuming from step %lld (t = %g s) of %s; %zu frames kept\n",
                   static_cast<long long>(resumed.state.step), run->time(), ckpt_path.c_str(), writer.frames_written());
  }
  if (!resuming) write_state(writer, run->particles(), 0, 0.0, moving);
  const OutputFile log_file =
      resuming ? continue_log(log_path, resumed.state.step, run->log_header()) : open_output(log_path, "the step log");
  std::FILE* log = log_file.get();
  if (!resuming) std::fprintf(log, "%s\n", run->log_header());

  // The step at which the checkpoint on disk was taken (a resumed run starts with its own).
  std::int64_t checkpointed = resuming ? resumed.state.step : -1;
  const auto save_checkpoint = [&] {
    if (o.checkpoint_every <= 0 || run->steps_taken() == checkpointed) return;
    // The step log first, so that it holds every row up to the checkpoint's step (the trajectory
    // already holds every frame up to it).
    std::fflush(log);
    Checkpoint ck;
    ck.run = identity;
    ck.state = run->state();
    ck.scene_text = scene_text;
    write_checkpoint(ckpt_path, ck);
    checkpointed = run->steps_taken();
  };

  interrupted = 0;
  auto previous = std::signal(SIGINT, on_interrupt);
  const std::int64_t first_step = run->steps_taken();
  Progress progress("step", scene.run.steps, o.quiet, first_step);
  float max_speed = 0.f;
  std::uint64_t clamped = 0;
  std::int64_t clamped_steps = 0;
  ContainedCount contained;
  int rc = 0;
  try {
    while (run->steps_taken() < scene.run.steps) {
      run->step();
      const std::int64_t step = run->steps_taken();
      max_speed = std::max(max_speed, run->max_speed());
      contained.add(step, run->contained(), !o.quiet);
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
      if (frame_due) write_state(writer, run->particles(), step, run->time(), moving);
      if (o.checkpoint_every > 0 && (step % o.checkpoint_every == 0 || step == scene.run.steps)) save_checkpoint();
      std::ostringstream detail;
      detail << "t=" << run->time() << " s, " << run->progress() << ", max|u| " << run->max_speed() << " m/s, fluid "
             << run->fluid();
      if (run->removed() > 0) detail << " (" << run->removed() << " removed)";
      progress.update(step, detail.str());
      if (interrupted) {
        if (!frame_due) write_state(writer, run->particles(), step, run->time(), moving);
        save_checkpoint();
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
      write_state(writer, run->particles(), run->steps_taken(), run->time(), moving);
    std::signal(SIGINT, previous);
    std::fprintf(stderr, "fgn simulate: %s\n  %zu frames (the last one the last good state, step %lld) are in %s\n",
                 e.what(), writer.frames_written(), static_cast<long long>(run->steps_taken()), out.c_str());
    return 4;
  }
  std::signal(SIGINT, previous);
  progress.finish();
  // A run with nothing left to do (resumed at its last step) still ends with a checkpoint.
  save_checkpoint();
  writer.close();

  if (!o.quiet) {
    const double wall = progress.elapsed_s();
    const std::int64_t steps = run->steps_taken() - first_step;
    std::fprintf(stderr, "done: %lld steps in %.2f s (%.3f ms/step), %zu frames in %s\n", static_cast<long long>(steps),
                 wall, steps > 0 ? 1e3 * wall / static_cast<double>(steps) : 0.0, writer.frames_written(), out.c_str());
    std::fprintf(stderr, "  fluid %zu (removed %zu), max speed %.3f m/s; %s\n", run->fluid(), run->removed(), max_speed,
                 run->summary().c_str());
    if (o.guard)
      std::fprintf(stderr, "  guard: %llu particle velocities slowed to %g m/s in %lld steps\n",
                   static_cast<unsigned long long>(clamped), scene.solver.max_speed, static_cast<long long>(clamped_steps));
    contained.summary();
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
  cmd->add_option("--checkpoint-every", opts->checkpoint_every,
                  "Write the solver state to <out>.ckpt.h5 every N steps and at the end (for --resume)")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--resume", opts->resume,
                  "Continue the trajectory RUN.h5 from its checkpoint RUN.ckpt.h5 (the other options as the run had "
                  "them): frames and log rows after the checkpoint are simulated again");
  cmd->add_flag("--overwrite", opts->overwrite, "Replace an existing trajectory file");
  cmd->add_flag("--compress", opts->compress, "Compress the trajectory (shuffle + deflate)");
  cmd->add_flag("--timing", opts->timing, "Report the time per step of each stage");
  cmd->add_flag("--guard", opts->guard,
                "Slow particles faster than solver.max_speed to it (reported) instead of stopping the run");
  cmd->add_flag("--fused", opts->fused,
                "FGN on the GPU: run the node networks through the fused kernels, which hold about half the device "
                "memory of the layer-by-layer inference but take longer (taken without asking when only they fit)");
  cmd->add_flag("-q,--quiet", opts->quiet, "No progress output");
  cmd->callback([opts] {
    const int rc = run_simulation(*opts);
    if (rc != 0) throw CLI::RuntimeError(rc);
  });
}

}  // namespace fgn::cli
