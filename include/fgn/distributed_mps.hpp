// The MPS solver over MPI ranks (docs/distributed.md), on the CPU or the GPU: each rank owns the
// fluid particles of its slab and the wall particles there, receives ghost copies of the fluid within
// distributed_ghost_width_l0 of its slab once per step, runs the stages before the pressure solve
// on owned and ghost particles alike (the ghosts' results, exact near the slab, are dropped), solves
// the pressure equation with the same conjugate-gradient recurrence as MpsSolver over the ranks'
// owned rows (ghost entries exchanged before every matrix-vector product, dot products summed over
// ranks), then corrects and migrates its own particles. With one rank it is MpsSolver's step. On
// the GPU the step runs on the device; the exchanges go through host memory.
//
// Emitters let fluid in, sinks drain it, moving boundaries move and guard mode slows runaway
// particles as in the single-process run. Not yet: reordering by cell, device buffers handed to MPI.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "fgn/backend.hpp"
#include "fgn/distributed.hpp"
#include "fgn/mps_constants.hpp"
#include "fgn/scene.hpp"
#include "fgn/solver_state.hpp"

namespace fgn {

// Ghost depth, in l0: the dependence chain of the stages before the pressure solve (viscosity at
// re_lap, collision, number density and divergence at re_n, the pressure equation's flags at re_lap)
// plus a step's travel.
inline constexpr float distributed_ghost_width_l0 = 11.5f;

struct DistributedMpsStats : dist::StepStats {
  int cg_iterations = 0;
  bool cg_converged = true;
  double cg_relative_residual = 0;
};

class DistributedMpsSolver {
 public:
  // Every rank passes the same scene; each builds it and keeps its share (collective). Each rank's
  // step runs on `backend`. Slabs along `axis`, rebalanced every `rebalance_every` steps (and on drift).
  DistributedMpsSolver(const dist::Communicator& comm, const Scene& scene, Backend backend = Backend::cpu,
                       int axis = 0, int rebalance_every = 100);
  // Continues a run from a saved state (a checkpoint of a run on any number of ranks; every rank
  // passes the same state). The continuation equals the uninterrupted run to within rounding (the
  // slabs, and with them the order of sums, start afresh).
  DistributedMpsSolver(const dist::Communicator& comm, const Scene& scene, const SolverState& state,
                       Backend backend = Backend::cpu, int axis = 0, int rebalance_every = 100);
  // The run's state: every particle on rank 0, empty on the others (collective).
  SolverState state() const;
  ~DistributedMpsSolver();

  void step();  // collective; throws SimulationError (every rank) with the state of before the step
  // Guard mode (as MpsSolver::set_guard): a finite step faster than solver.max_speed stands with the
  // particles faster than it slowed to it, instead of stopping the run.
  void set_guard(bool on);
  std::int64_t steps_taken() const;
  double time() const;
  const DistributedMpsStats& last_stats() const;
  const LatticeConstants& lattice() const;
  const dist::SlabDecomposition& slabs() const;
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
