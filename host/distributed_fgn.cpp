// The FGN step over MPI ranks (include/fgn/distributed_fgn.hpp): FgnSolver's step on each rank's
// share with a deep ghost layer, the solver kept from step to step (FgnSolver::reset_particles).
#include "fgn/distributed_fgn.hpp"

#include <algorithm>
#include <cmath>

#include "fgn/context.hpp"
#include "fgn/detail/particle_ops.hpp"
#include "fgn/error.hpp"
#include "fgn/fgn_solver.hpp"
#include "distributed_share.hpp"

namespace fgn {

float distributed_fgn_ghost_width_l0(const nn::FgnModel& model, float re_n_l0) {
  float depth = 2.f * re_n_l0;  // the number density and the pressure gradient
  for (nn::NetRole r : {nn::NetRole::advection, nn::NetRole::collision, nn::NetRole::pressure}) {
    const nn::NetModel& m = model.net(r);
    depth += static_cast<float>(std::max(1, m.config.layers)) * m.cutoff_l0;
  }
  return depth + 1.75f;  // a step's travel
}

struct DistributedFgnSolver::Impl {
  dist::Communicator comm;
  Scene scene;
  // The scene of each rank's local step: no emitters, sinks or speed limit there (this class lets
  // out, drains, checks and guards its own particles over every rank).
  Scene local_scene;
  nn::FgnModel model;
  std::string model_path;
  LatticeConstants lattice;
  int rebalance_every;
  std::unique_ptr<RankShare> share;
  Context ctx;
  Context host{Backend::cpu};
  std::unique_ptr<MovingBoundary> moving;  // of the whole boundary (RankShare::boundary_all)
  std::unique_ptr<FgnSolver> solver;  // the single-rank step on this rank's share, kept between steps
  std::int64_t steps = 0;
  std::unique_ptr<DistributedBookkeeping> book;
  DistributedFgnStats stats;

  Impl(const dist::Communicator& cm, const Scene& s, const nn::FgnModel& m, const std::string& path, Backend backend,
       int axis, int every, const SolverState* saved)
      : comm(cm), scene(s), model(m), model_path(path), rebalance_every(every), ctx(backend) {
    nn::check_model_for_scene(model, model_path, scene);
    const float width = distributed_fgn_ghost_width_l0(model, s.solver.mps.re_number_density) * s.physics.l0;
    // Every rank's local run works on the whole run's domain.
    if (saved) {
      lattice = saved->lattice;
      scene.domain = saved->domain;
      steps = saved->step;
      share = std::make_unique<RankShare>(comm, *saved, axis, width);
      book = std::make_unique<DistributedBookkeeping>(s, steps, saved->removed, nullptr);
    } else {
      const HostParticles initial = build_particles(s);
      lattice = initial_lattice_constants(initial, s.physics.l0, s.solver.mps.re_number_density, s.solver.mps.re_laplacian);
      if (!scene.domain) scene.domain = scene_domain(s, initial);
      share = std::make_unique<RankShare>(comm, initial, axis, width);
      book = std::make_unique<DistributedBookkeeping>(s, 0, 0, &initial);
    }
    local_scene = scene;
    local_scene.sinks.clear();
    local_scene.emitters.clear();
    local_scene.solver.max_speed = INFINITY;
    moving = std::make_unique<MovingBoundary>(host, s, share->boundary_all.size());
    place_boundary();
    book->count(stats, *share, steps, StepHealth{});
  }

  // The whole boundary at the run's time (moving bodies placed there), this rank's share selected.
  void place_boundary() { share->place_boundary(host, *moving, static_cast<double>(steps) * scene.physics.dt); }

  void step() {
    book->remove_due(*share, steps, *scene.domain);
    share->rebalance_when_due(steps, rebalance_every);
    book->emit_due(*share, steps);
    std::vector<dist::Particle>& owned = share->owned;
    const std::vector<dist::Particle> ghosts = dist::gather_ghosts(comm, share->slabs, owned, share->ghost_width);
    HostParticles local;
    for (std::uint32_t i : share->boundary_local)
      local.push_back(share->boundary_all.position[i], share->boundary_all.velocity[i], share->boundary_all.kind[i]);
    const std::size_t nb = local.size(), nf_own = owned.size();
    for (const dist::Particle& q : owned) local.push_back(q.x, q.u, ParticleKind::fluid);
    for (const dist::Particle& q : ghosts) local.push_back(q.x, q.u, ParticleKind::fluid);

    // The single-rank step on the share; its failure on any rank fails the step on all of them.
    std::vector<dist::Particle> next = owned;
    std::string failure;
    try {
      // As a fresh solver each step (step count 0: reordered by cell, nothing removed: the removal
      // is this class's own), without building one; its boundary is this rank's share, and its
      // clock the run's.
      const BoundaryShare bs{{share->boundary_local.data(), share->boundary_local.size()}, steps};
      if (solver) {
        solver->reset_particles(local, 0, &bs);
      } else {
        solver = std::make_unique<FgnSolver>(ctx, local_scene, local, model, model_path, &lattice, &bs);
      }
      solver->step();
      const ParticleSet& ps = solver->particles();
      const HostParticles h = ps.to_host();
      std::vector<std::uint32_t> id(h.size());
      std::vector<float> p(h.size()), n(h.size());
      ps.id.copy_to_host(id.data());
      ps.pressure.copy_to_host(p.data());
      ps.number_density.copy_to_host(n.data());
      for (std::size_t i = ps.fluid_begin(); i < h.size(); ++i) {
        if (id[i] < nb || id[i] >= nb + nf_own) continue;  // a ghost's result
        dist::Particle& q = next[id[i] - nb];
        q.x = h.position[i];
        q.u = h.velocity[i];
        q.pressure = p[i];
        q.number_density = n[i];
      }
    } catch (const SimulationError& e) {
      failure = e.what();
    }
    const StepHealth health = step_health(comm, scene, next, scene.solver.max_speed, book->guard, !failure.empty());
    const double max_speed = health.max_speed;
    if (!health.ok)
      throw SimulationError(detail::concat("distributed FGN step ", steps + 1, ": ",
                                           !failure.empty()           ? failure
                                           : std::isfinite(max_speed) ? detail::concat("a particle reached ", max_speed,
                                                                                       " m/s, above solver.max_speed")
                                                                      : std::string("a non-finite state")),
                            steps + 1);
    owned = std::move(next);
    dist::migrate(comm, share->slabs, owned);
    steps += 1;
    place_boundary();
    book->count(stats, *share, steps, health);
  }
};

DistributedFgnSolver::DistributedFgnSolver(const dist::Communicator& comm, const Scene& scene, const nn::FgnModel& model,
                                           const std::string& model_path, Backend backend, int axis,
                                           int rebalance_every)
    : impl_(std::make_unique<Impl>(comm, scene, model, model_path, backend, axis, rebalance_every, nullptr)) {}
DistributedFgnSolver::DistributedFgnSolver(const dist::Communicator& comm, const Scene& scene, const SolverState& state,
                                           const nn::FgnModel& model, const std::string& model_path, Backend backend,
                                           int axis, int rebalance_every)
    : impl_(std::make_unique<Impl>(comm, scene, model, model_path, backend, axis, rebalance_every, &state)) {}
SolverState DistributedFgnSolver::state() const {
  return impl_->share->state(impl_->steps, impl_->book->removed(), impl_->lattice, *impl_->scene.domain);
}
DistributedFgnSolver::~DistributedFgnSolver() = default;
void DistributedFgnSolver::step() { impl_->step(); }
void DistributedFgnSolver::set_guard(bool on) { impl_->book->guard = on; }
std::int64_t DistributedFgnSolver::steps_taken() const { return impl_->steps; }
double DistributedFgnSolver::time() const { return static_cast<double>(impl_->steps) * impl_->scene.physics.dt; }
const DistributedFgnStats& DistributedFgnSolver::last_stats() const { return impl_->stats; }
const std::vector<dist::Particle>& DistributedFgnSolver::owned() const { return impl_->share->owned; }
const HostParticles& DistributedFgnSolver::boundary() const { return impl_->share->boundary_all; }
std::vector<dist::Particle> DistributedFgnSolver::gather_fluid() const { return impl_->share->gather_all(); }

}  // namespace fgn
