// The FGN simulator (paper §3.6, DESIGN.md §4): per step, graph 1 at the advection cutoff on xⁿ →
// advection net → advect (eqs. 18–20) → collision net on graph 1's close pairs at x* (eqs. 21–23) →
// number density at x** → graph 2 at the pressure cutoff → pressure net (eq. 24) → the MPS pressure
// gradient and the final update (eqs. 25–26). Runs on either backend; the step keeps all particle
// data on the device.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "fgn/context.hpp"
#include "fgn/mps_constants.hpp"
#include "fgn/nn/model.hpp"
#include "fgn/particles.hpp"
#include "fgn/scene.hpp"
#include "fgn/solver_state.hpp"
#include "fgn/timer.hpp"

namespace fgn {

struct FgnStepStats {
  std::int64_t step = 0;
  std::uint32_t collision_pairs = 0;   // edges of the collision net this step
  std::uint32_t pressure_nodes = 0;    // particles carrying pressure
  float max_speed = 0.f;
  std::size_t fluid = 0, removed = 0;
  std::size_t emitted = 0, drained = 0;  // let in by emitters, taken out by sinks (of removed)
  std::uint32_t clamped = 0;           // guard mode: particles slowed to solver.max_speed after this step
  std::uint32_t contained = 0;         // particles put back from inside a container wall after this step
};

enum FgnStage : int {
  fgn_graph1 = 0,
  fgn_advection,
  fgn_collision,
  fgn_density,
  fgn_graph2,
  fgn_pressure,
  fgn_correction,
  fgn_bookkeeping,
  fgn_stage_count
};
std::vector<std::string> fgn_stage_names();

// A share of a scene's boundary (one rank's, in a distributed run): boundary particle k of the
// solver's particles is the scene's boundary particle ids[k] (the order of build_particles), and
// the solver's step 0 is the run's step `clock_step`, at whose times the moving bodies are placed.
struct BoundaryShare {
  Span<const std::uint32_t> ids;
  std::int64_t clock_step = 0;
};

class FgnSolver {
 public:
  // The model must hold all three networks, trained at the scene's l0 (fgn::Error otherwise).
  // n0 and λ are taken from `initial`, or from `lattice` when given (a run restarted from a later
  // state keeps the constants of its initial lattice).
  // `share`: the particles' boundary is that share of the scene's (for moving boundaries).
  FgnSolver(Context& ctx, const Scene& scene, const HostParticles& initial, const nn::FgnModel& model,
            const std::string& model_path, const LatticeConstants* lattice = nullptr,
            const BoundaryShare* share = nullptr);
  // Continues a run from a saved state, as MpsSolver's constructor of the same signature.
  FgnSolver(Context& ctx, const Scene& scene, const SolverState& state, const nn::FgnModel& model,
            const std::string& model_path);
  ~FgnSolver();
  FgnSolver(const FgnSolver&) = delete;
  FgnSolver& operator=(const FgnSolver&) = delete;

  // One step; SimulationError (state put back) on NaN or a particle faster than solver.max_speed.
  void step();
  // The solver as if built again on `particles` (dummy, wall, fluid order; ids become their indices)
  // after `steps_taken` steps, keeping its lattice constants, domain, networks and buffers: a
  // distributed run's next share without building the solver again (the next step then equals a
  // new solver's bit for bit). Not for scenes with emitters or sinks; with moving boundaries, only
  // with the boundary's `share` of the scene's.
  void reset_particles(const HostParticles& particles, std::int64_t steps_taken, const BoundaryShare* share = nullptr);

  const ParticleSet& particles() const;
  std::int64_t steps_taken() const;
  double time() const;
  const FgnStepStats& last_stats() const;
  // The state carried from step to step (copied to the host), to continue the run later.
  SolverState state() const;
  const LatticeConstants& lattice() const;
  const Aabb& domain() const;

  // On the GPU, runs the advection and pressure nets through the fused inference kernels
  // (fgn/nn/fused.hpp) where their configuration allows; off by default. No effect on the CPU.
  // A solver whose layer-by-layer inference does not fit the GPU's free memory (memory_estimate.hpp)
  // starts with the fused inference on (fused_for_memory()), and refuses to turn it off
  // (OutOfDeviceMemory).
  void set_fused_inference(bool on);
  // Guard mode, as MpsSolver::set_guard.
  void set_guard(bool on);
  bool fused_inference() const;
  bool fused_for_memory() const;

  void enable_timing(bool on);
  const StageTimer* timer() const;
  void reset_timing();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fgn
