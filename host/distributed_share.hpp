// What one rank holds in a distributed run (docs/distributed.md): its own fluid particles, the
// scene's wall and dummy particles within its slab grown by the ghost width, and the slabs. Shared
// by the distributed solvers; private to host/.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "fgn/distributed.hpp"
#include "fgn/particles.hpp"
#include "fgn/scene.hpp"
#include "fgn/solver_state.hpp"
#include "emitter_schedule.hpp"
#include "moving_boundary.hpp"

namespace fgn {

class RankShare {
 public:
  // From the scene's particles (every rank passes the same): an interleaved first share of the fluid
  // (ids are indices into `initial`), then balanced slabs (collective).
  RankShare(const dist::Communicator& comm, const HostParticles& initial, int axis, float ghost_width);
  // From a saved state (a checkpoint, which every rank reads): its boundary and its fluid, with their
  // ids, pressures and number densities (collective).
  RankShare(const dist::Communicator& comm, const SolverState& state, int axis, float ghost_width);
  // The run's state for a checkpoint: every particle on rank 0 (boundary, then the fluid by id), an
  // empty state on the others (collective).
  SolverState state(std::int64_t step, std::size_t removed, const LatticeConstants& lattice, const Aabb& domain) const;

  // Slabs on the present distribution, the particles to their owners, this rank's boundary (collective).
  void rebalance();
  // Before step `steps`: rebalances every `every` steps (0: never on that schedule) and, checked
  // every drift_spacing steps, whenever the largest rank's fluid exceeds the mean share by the
  // factor drift_imbalance (collective; the check is two reductions of one number). True when it
  // rebalanced.
  bool rebalance_when_due(std::int64_t steps, int every);
  static constexpr double drift_imbalance = 1.2;
  static constexpr std::int64_t drift_spacing = 10;
  // This rank's boundary: the particles of boundary_all within its slab grown by the ghost width,
  // their pressures kept (after the slabs changed or the boundary moved).
  void select_boundary();
  // Moving boundaries: every rank places the whole boundary at time t (s) and selects its share again.
  void place_boundary(Context& host, const MovingBoundary& moving, double t);
  // Removes this rank's fluid outside the closed box `domain` or inside one of the sinks (as
  // FluidBookkeeping does every removal_every steps); returns how many every rank removed, and of
  // those how many in sinks (collective).
  struct Removed {
    std::uint64_t total = 0, drained = 0;
  };
  Removed remove_outside(const Aabb& domain, const std::vector<Sink>& sinks);
  // Before step `steps`: the emitters' layers due then (every rank advances the same schedule) join
  // the fluid of the ranks whose slabs hold them, and the inflow buffer moves this rank's particles
  // of it, as FluidBookkeeping::begin_step does.
  void emit(EmitterSchedule& schedule, std::int64_t steps);
  // Every rank's fluid particles sorted by id, on rank 0 (empty on the others; collective).
  std::vector<dist::Particle> gather_all() const;

  dist::Communicator comm;
  int axis;
  float ghost_width;
  dist::SlabDecomposition slabs;
  std::vector<dist::Particle> owned;
  HostParticles boundary_all;                 // the scene's wall and dummy particles (id = index), with
                                              // the velocities of moving bodies
  std::vector<std::uint32_t> boundary_local;  // this rank's: indices into boundary_all, dummy first
  std::vector<float> boundary_pressure;       // per local boundary particle
  std::uint32_t nd_local = 0;                 // dummy particles among them
  std::uint64_t rebalances = 0;               // since this share was made, the first included
};

// The health of a distributed step, as FluidBookkeeping::check over every rank's fluid (collective):
// the largest speed of `fluid` over the ranks (+inf for a non-finite state, or where any rank passes
// `failed`). In guard mode a finite state faster than `limit` stands, with the particles faster than
// it slowed to it (detail::ClampSpeedOp); `clamped` counts them over the ranks. `ok`: the step stands.
struct StepHealth {
  double max_speed = 0;
  std::uint64_t clamped = 0;
  std::uint64_t contained = 0;  // put back from inside the scene's container walls first
  bool ok = true;
};
StepHealth step_health(const dist::Communicator& comm, const Scene& scene, std::vector<dist::Particle>& fluid,
                       float limit, bool guard, bool failed);

// What both distributed solvers do to the fluid besides the physics, as FluidBookkeeping does in one
// process: removal from the domain and drainage by the sinks on its schedule, the emitters, guard
// mode, and the counts of a step.
class DistributedBookkeeping {
 public:
  // For a run after `steps_taken` steps with `removed` particles removed so far; `initial`: the
  // scene's particles of a fresh run (null when resumed: they are built if the emitters need their
  // count, the first new id).
  DistributedBookkeeping(const Scene& scene, std::int64_t steps_taken, std::uint64_t removed,
                         const HostParticles* initial);
  // Before step `steps`: the removal when due (collective).
  void remove_due(RankShare& share, std::int64_t steps, const Aabb& domain);
  // Before step `steps`, after any rebalance: the emitters' layers due (RankShare::emit).
  void emit_due(RankShare& share, std::int64_t steps);
  // The counts after step `step`, with the health check's result (collective: the fluid is summed).
  void count(dist::StepStats& st, const RankShare& share, std::int64_t step, const StepHealth& health) const;
  std::uint64_t removed() const { return removed_; }
  bool guard = false;

 private:
  std::vector<Sink> sinks_;
  std::unique_ptr<EmitterSchedule> emitters_;  // null without emitters
  std::uint64_t removed_ = 0, drained_ = 0;
};

}  // namespace fgn
