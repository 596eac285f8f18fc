// The MPS solver (Moving Particle Semi-implicit, Koshizuka & Oka 1996, with the mixed divergence /
// density source of Lee et al. 2011): the ground truth that produces training labels and the classical
// baseline. DESIGN.md §3 gives the step; include/fgn/detail/mps_ops.hpp holds its formulas.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "fgn/context.hpp"
#include "fgn/error.hpp"
#include "fgn/mps_constants.hpp"
#include "fgn/particles.hpp"
#include "fgn/scene.hpp"
#include "fgn/solver_state.hpp"
#include "fgn/span.hpp"
#include "fgn/timer.hpp"

namespace fgn {

struct MpsStepStats {
  std::int64_t step = 0;           // number of the step just taken (the state is at time step · dt)
  int cg_iterations = 0;
  bool cg_converged = false;
  double cg_residual = 0.0;        // ‖b − A p‖ of the solution (true residual, recomputed)
  double cg_relative_residual = 0.0;
  std::uint32_t unknowns = 0;      // pressure unknowns (fluid and wall particles below the free surface)
  float max_speed = 0.f;           // m/s, over fluid particles
  std::size_t fluid = 0;           // fluid particles in the simulation
  std::size_t removed = 0;         // fluid particles removed (left the domain or drained) since the start
  std::size_t emitted = 0;         // fluid particles let in by emitters since the start
  std::size_t drained = 0;         // of the removed, those taken out by sinks
  std::uint32_t clamped = 0;       // guard mode: particles slowed to solver.max_speed after this step
  std::uint32_t contained = 0;     // particles put back from inside a container wall after this step
};

// Stages of a step, for timing (the paper's Table 5 breakdown).
enum MpsStage : int {
  mps_neighbor_search = 0,
  mps_viscosity,
  mps_collision,
  mps_density,
  mps_assemble,
  mps_pressure_solve,
  mps_correction,
  mps_bookkeeping,
  mps_stage_count
};
std::vector<std::string> mps_stage_names();

// Receives the intermediate states of each step (the training labels of DESIGN.md §3). The
// ParticleSet and spans live in the solver's memory space and are valid during the call only.
class MpsObserver {
 public:
  virtual ~MpsObserver() = default;
  // State xⁿ, vⁿ; a_adv = ν⟨∇²u⟩ + g per fluid particle (label of the advection net).
  virtual void on_advection(std::int64_t step, const ParticleSet& state, Span<const Vec3> a_adv) = 0;
  // State x*, v* (after advection); Δv per fluid particle (label of the collision net).
  virtual void on_collision(std::int64_t step, const ParticleSet& state, Span<const Vec3> dv) = 0;
  // State x**, v** (after collision), number density n* and pressure p = max(solution, 0) of every
  // particle; `solution`: the pressure equation's solution before that clamp, per solver row
  // (particle nd + r; 0 above the free surface), the label of the pressure net.
  virtual void on_pressure(std::int64_t step, const ParticleSet& state, Span<const double> solution) = 0;
};

class MpsSolver {
 public:
  // `initial` must be ordered dummy, wall, fluid (build_particles does that). n0, n0_lap and λ are
  // taken from it.
  MpsSolver(Context& ctx, const Scene& scene, const HostParticles& initial);
  // Continues a run from a saved state (state() of a solver of the same scene, e.g. from a
  // checkpoint): its particles, step count, removed count, domain and lattice constants. On the
  // same backend the steps that follow are bit for bit those the saved solver would have taken.
  MpsSolver(Context& ctx, const Scene& scene, const SolverState& state);
  ~MpsSolver();
  MpsSolver(const MpsSolver&) = delete;
  MpsSolver& operator=(const MpsSolver&) = delete;

  // One time step. Throws SimulationError (with the state put back to before the step) when the step
  // produced a non-finite value or a particle faster than the scene's solver.max_speed.
  void step();

  const ParticleSet& particles() const;
  std::int64_t steps_taken() const;
  double time() const;
  const MpsStepStats& last_stats() const;
  // The state carried from step to step (copied to the host), to continue the run later.
  SolverState state() const;
  const LatticeConstants& lattice() const;
  const Aabb& domain() const;
  Context& context() const;

  void set_observer(MpsObserver* observer);
  // Guard mode: a step that leaves particles faster than the scene's solver.max_speed (but finite)
  // slows them to it and goes on, counting them in last_stats().clamped, instead of stopping the run.
  void set_guard(bool on);
  // Per-stage timing (events on the GPU); off by default.
  void enable_timing(bool on);
  const StageTimer* timer() const;
  void reset_timing();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fgn
