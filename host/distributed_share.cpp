#include "distributed_share.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <optional>

#include "fgn/detail/particle_ops.hpp"
#include "fgn/error.hpp"
#include "fluid_bookkeeping.hpp"

namespace fgn {
RankShare::RankShare(const dist::Communicator& c, const HostParticles& initial, int ax, float width)
    : comm(c), axis(ax), ghost_width(width) {
  const std::size_t nb = initial.counts().boundary();
  for (std::size_t i = 0; i < nb; ++i) boundary_all.push_back(initial.position[i], Vec3{}, initial.kind[i]);
  for (std::size_t i = nb; i < initial.size(); ++i)
    if (static_cast<int>((i - nb) % static_cast<std::size_t>(comm.size())) == comm.rank())
      owned.push_back({initial.position[i], initial.velocity[i], 0.f, 0.f, static_cast<std::uint32_t>(i)});
  rebalance();
}

RankShare::RankShare(const dist::Communicator& c, const SolverState& st, int ax, float width)
    : comm(c), axis(ax), ghost_width(width) {
  check_solver_state(st, "distributed run: the saved state");
  const HostParticles& h = st.particles;
  const std::size_t nb = h.counts().boundary();
  for (std::size_t i = 0; i < nb; ++i) {
    FGN_EXPECTS(st.id[i] == i, "distributed run: the saved state's boundary particle ", i, " has id ", st.id[i],
                " (boundary ids are their indices)");
    boundary_all.push_back(h.position[i], h.velocity[i], h.kind[i]);
  }
  for (std::size_t i = nb; i < h.size(); ++i)
    if (static_cast<int>((i - nb) % static_cast<std::size_t>(comm.size())) == comm.rank())
      owned.push_back({h.position[i], h.velocity[i], st.pressure[i], st.number_density[i], st.id[i]});
  rebalance();
  // The walls' pressures (the CG's warm start) of this rank's boundary.
  for (std::size_t k = 0; k < boundary_local.size(); ++k) boundary_pressure[k] = st.pressure[boundary_local[k]];
}

SolverState RankShare::state(std::int64_t step, std::size_t removed, const LatticeConstants& lattice,
                             const Aabb& domain) const {
  const std::vector<dist::Particle> all = gather_all();
  SolverState st;
  st.step = step;
  st.removed = removed;
  st.lattice = lattice;
  st.domain = domain;
  if (comm.rank() != 0) return st;
  for (std::size_t i = 0; i < boundary_all.size(); ++i) {
    st.particles.push_back(boundary_all.position[i], boundary_all.velocity[i], boundary_all.kind[i]);
    st.pressure.push_back(0.f);  // a wall's pressure is rebuilt by the first step
    st.number_density.push_back(0.f);
    st.id.push_back(static_cast<std::uint32_t>(i));
  }
  for (const dist::Particle& q : all) {
    st.particles.push_back(q.x, q.u, ParticleKind::fluid);
    st.pressure.push_back(q.pressure);
    st.number_density.push_back(q.number_density);
    st.id.push_back(q.id);
  }
  return st;
}

bool RankShare::rebalance_when_due(std::int64_t steps, int every) {
  bool due = every > 0 && steps > 0 && steps % every == 0;
  if (!due && steps > 0 && steps % drift_spacing == 0 && comm.size() > 1) {
    const auto mine = static_cast<std::uint64_t>(owned.size());
    const double largest = comm.max(static_cast<double>(mine));
    const double mean = static_cast<double>(comm.sum(mine)) / comm.size();
    due = largest > drift_imbalance * mean;
  }
  if (!due) return false;
  rebalance();
  return true;
}

void RankShare::rebalance() {
  ++rebalances;
  std::vector<Vec3> xs;
  xs.reserve(owned.size());
  for (const dist::Particle& q : owned) xs.push_back(q.x);
  slabs = dist::SlabDecomposition::balanced(comm, {xs.data(), xs.size()}, axis);
  dist::migrate(comm, slabs, owned);
  select_boundary();
}

void RankShare::place_boundary(Context& host, const MovingBoundary& moving, double t) {
  if (!moving.active()) return;
  moving.place(host, boundary_all.position.data(), boundary_all.velocity.data(), t);
  select_boundary();
}

void RankShare::select_boundary() {
  const float lo = slabs.lo(comm.rank()) - ghost_width, hi = slabs.hi(comm.rank()) + ghost_width;
  // Both selections list indices in increasing order, so the kept pressures follow by a merge.
  const std::vector<std::uint32_t> old_local = std::move(boundary_local);
  const std::vector<float> old_pressure = std::move(boundary_pressure);
  boundary_local.clear();
  boundary_pressure.clear();
  nd_local = 0;
  std::size_t k = 0;
  for (std::size_t i = 0; i < boundary_all.size(); ++i) {  // dummy then wall, as boundary_all
    const float a = dist::axis_coordinate(boundary_all.position[i], axis);
    if (a < lo || a >= hi) continue;
    while (k < old_local.size() && old_local[k] < i) ++k;
    boundary_local.push_back(static_cast<std::uint32_t>(i));
    boundary_pressure.push_back(k < old_local.size() && old_local[k] == i ? old_pressure[k] : 0.f);
    if (boundary_all.kind[i] == ParticleKind::dummy) ++nd_local;
  }
}

RankShare::Removed RankShare::remove_outside(const Aabb& domain, const std::vector<Sink>& sinks) {
  FGN_EXPECTS(sinks.size() <= detail::KeepOutsideSinksOp::max_boxes, "at most ", detail::KeepOutsideSinksOp::max_boxes,
              " sinks");
  detail::KeepOutsideSinksOp in_sink{};
  in_sink.boxes = static_cast<int>(sinks.size());
  for (std::size_t b = 0; b < sinks.size(); ++b) in_sink.lo[b] = sinks[b].box.min, in_sink.hi[b] = sinks[b].box.max;
  std::uint64_t drained = 0, outside = 0;
  std::size_t kept = 0;
  for (const dist::Particle& q : owned) {
    std::uint32_t keep_sink = 1, keep_domain = 1;
    if (!sinks.empty()) {
      detail::KeepOutsideSinksOp op = in_sink;
      op.x = &q.x;
      op.keep = &keep_sink;
      op(0);
    }
    detail::KeepInsideOp{&q.x, 0, domain.min, domain.max, &keep_domain}(0);
    if (!keep_sink) ++drained;
    else if (!keep_domain) ++outside;
    else owned[kept++] = q;
  }
  owned.resize(kept);
  Removed r;
  r.drained = comm.sum(drained);
  r.total = r.drained + comm.sum(outside);
  return r;
}

void RankShare::emit(EmitterSchedule& schedule, std::int64_t steps) {
  for (const EmitterSchedule::Release& r : schedule.advance(steps)) {
    const std::vector<Vec3>& layer = schedule.layer(r.source);
    const std::size_t count = layer.size();
    std::vector<Vec3> x(count), u(count);
    std::vector<float> p(count), n(count);
    std::vector<std::uint32_t> id(count);
    std::vector<ParticleKind> kind(count);
    const detail::EmitOp op{layer.data(), r.shift, schedule.velocity(r.source), 0, r.id0, x.data(), u.data(),
                            p.data(), n.data(), id.data(), kind.data()};
    for (std::uint32_t k = 0; k < count; ++k) {
      op(k);
      if (slabs.owner(x[k]) == comm.rank()) owned.push_back({x[k], u[k], p[k], n[k], id[k]});
    }
  }
  std::vector<const Vec3*> layers;
  for (std::size_t s = 0; s < schedule.sources(); ++s) layers.push_back(schedule.layer(s).data());
  detail::ForceInflowOp inflow = schedule.inflow(steps, layers);
  if (inflow.layers == 0) return;
  for (dist::Particle& q : owned) {
    inflow.id = &q.id;
    inflow.x = &q.x;
    inflow.u = &q.u;
    inflow.first = 0;
    inflow(0);
  }
}

DistributedBookkeeping::DistributedBookkeeping(const Scene& scene, std::int64_t steps_taken, std::uint64_t removed,
                                               const HostParticles* initial)
    : sinks_(scene.sinks), removed_(removed) {
  if (scene.emitters.empty()) return;
  const std::size_t first_id = initial ? initial->size() : build_particles(scene).size();
  emitters_ = std::make_unique<EmitterSchedule>(scene, first_id, steps_taken);
}

void DistributedBookkeeping::remove_due(RankShare& share, std::int64_t steps, const Aabb& domain) {
  if (steps == 0 || steps % FluidBookkeeping::removal_every != 0) return;
  const RankShare::Removed r = share.remove_outside(domain, sinks_);
  removed_ += r.total;
  drained_ += r.drained;
}

void DistributedBookkeeping::emit_due(RankShare& share, std::int64_t steps) {
  if (emitters_) share.emit(*emitters_, steps);
}

void DistributedBookkeeping::count(dist::StepStats& st, const RankShare& share, std::int64_t step,
                                   const StepHealth& health) const {
  st.step = step;
  st.max_speed = static_cast<float>(health.max_speed);
  st.fluid = share.comm.sum(static_cast<std::uint64_t>(share.owned.size()));
  st.removed = removed_;
  st.drained = drained_;
  st.emitted = emitters_ ? emitters_->emitted() : 0;
  st.clamped = health.clamped;
  st.contained = health.contained;
  st.rebalances = share.rebalances;
}

StepHealth step_health(const dist::Communicator& comm, const Scene& scene, std::vector<dist::Particle>& fluid,
                       float limit, bool guard, bool failed) {
  StepHealth h;
  if (std::optional<detail::ContainOp> walls = FluidBookkeeping::container_walls(scene)) {
    // The same on every rank: the sum is collective.
    std::uint64_t contained = 0;
    if (!failed) {
      for (dist::Particle& q : fluid) {
        walls->x = &q.x;
        walls->u = &q.u;
        walls->first = 0;
        contained += (*walls)(0);
      }
    }
    h.contained = comm.sum(contained);
  }
  float speed = 0.f;  // +inf for a non-finite state
  for (const dist::Particle& q : fluid) speed = std::max(speed, detail::HealthOp{&q.x, &q.u, 0}(0));
  h.max_speed = comm.max(failed ? static_cast<double>(INFINITY) : static_cast<double>(speed));
  if (h.max_speed <= static_cast<double>(limit)) return h;
  h.ok = guard && std::isfinite(h.max_speed);
  if (!h.ok) return h;
  std::uint64_t clamped = 0;
  for (dist::Particle& q : fluid) clamped += detail::ClampSpeedOp{&q.u, 0, limit}(0);
  h.clamped = comm.sum(clamped);
  return h;
}

std::vector<dist::Particle> RankShare::gather_all() const {
  std::vector<std::uint8_t> bytes(owned.size() * sizeof(dist::Particle));
  if (!owned.empty()) std::memcpy(bytes.data(), owned.data(), bytes.size());
  std::vector<std::vector<std::uint8_t>> send(static_cast<std::size_t>(comm.size()));
  send[0] = std::move(bytes);
  std::vector<dist::Particle> all;
  for (const auto& b : comm.exchange(send)) {
    const std::size_t k = b.size() / sizeof(dist::Particle), at = all.size();
    all.resize(at + k);
    if (k > 0) std::memcpy(all.data() + at, b.data(), b.size());
  }
  std::sort(all.begin(), all.end(), [](const dist::Particle& a, const dist::Particle& b) { return a.id < b.id; });
  return all;
}

}  // namespace fgn
