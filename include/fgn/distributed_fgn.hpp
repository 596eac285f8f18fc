// The FGN simulator over MPI ranks (docs/distributed.md), on the CPU or the GPU (each rank's step
// runs on the backend given; the exchanges go through host memory). FGN has no global solve, so
// each rank runs the single-rank step (FgnSolver) on its own fluid, the ghost copies of the fluid
// within distributed_fgn_ghost_width_l0 of its slab and its share of the boundary, and keeps the
// results of its own particles: exact, as every quantity of an owned particle depends only on
// particles within that depth (the chain of the graphs, message-passing layers, number density and
// gradient). One ghost exchange and one migration per step.
//
// Emitters let fluid in, sinks drain it, moving boundaries move and guard mode slows runaway
// particles as in the single-process run. Not yet: device buffers in the exchanges.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "fgn/backend.hpp"
#include "fgn/distributed.hpp"
#include "fgn/mps_constants.hpp"
#include "fgn/nn/model.hpp"
#include "fgn/scene.hpp"
#include "fgn/solver_state.hpp"

namespace fgn {

// Ghost depth, in l0: 2 advection layers at 1.86 l0, the collision's 0.92 l0, the number density at
// 2.1 l0, 2 pressure layers at 1.705 l0 and the gradient at 2.1 l0 (12.25 l0 for the paper's
// architecture), plus a step's travel. Models with other layer counts or radii get their own chain.
float distributed_fgn_ghost_width_l0(const nn::FgnModel& model, float re_n_l0);

using DistributedFgnStats = dist::StepStats;

class DistributedFgnSolver {
 public:
  // Every rank passes the same scene and model (collective).
  DistributedFgnSolver(const dist::Communicator& comm, const Scene& scene, const nn::FgnModel& model,
                       const std::string& model_path, Backend backend = Backend::cpu, int axis = 0,
                       int rebalance_every = 100);
  // Continues a run from a saved state, as DistributedMpsSolver's constructor of this form.
  DistributedFgnSolver(const dist::Communicator& comm, const Scene& scene, const SolverState& state,
                       const nn::FgnModel& model, const std::string& model_path, Backend backend = Backend::cpu,
                       int axis = 0, int rebalance_every = 100);
  ~DistributedFgnSolver();
  // The run's state: every particle on rank 0, empty on the others (collective).
  SolverState state() const;

  void step();  // collective; throws SimulationError (every rank) with the state of before the step
  // Guard mode (as MpsSolver::set_guard): a finite step faster than solver.max_speed stands with the
  // particles faster than it slowed to it, instead of stopping the run.
  void set_guard(bool on);
  std::int64_t steps_taken() const;
  double time() const;
  const DistributedFgnStats& last_stats() const;
  // This rank's fluid particles.
  const std::vector<dist::Particle>& owned() const;
  // Every rank's fluid particles sorted by id, on rank 0 (empty on the others; collective).
  std::vector<dist::Particle> gather_fluid() const;
  // The scene's wall and dummy particles at the run's time, on every rank (moving bodies placed).
  const HostParticles& boundary() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fgn
