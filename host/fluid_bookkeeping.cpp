#include "fluid_bookkeeping.hpp"

#include <cmath>

#include "fgn/detail/parallel.hpp"
#include "fgn/detail/particle_ops.hpp"
#include "fgn/detail/primitives.hpp"
#include "fgn/error.hpp"
#include "fgn/mps.hpp"

FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::KeepInsideOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::KeepOutsideSinksOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::EmitOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::ForceInflowOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::ScatterKeptOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::GatherFluidOp)
FGN_DECLARE_CUDA_MAX(fgn::detail::HealthOp)
FGN_DECLARE_CUDA_COUNT(fgn::detail::ClampSpeedOp)
FGN_DECLARE_CUDA_COUNT(fgn::detail::ContainOp)

namespace fgn {

namespace {
template <class T>
void copy_range(T* dst, const T* src, std::size_t count, MemorySpace space, detail::StreamHandle stream) {
  if (count > 0) detail::copy_bytes(dst, space, src, space, count * sizeof(T), stream);
}
}  // namespace

void FluidBookkeeping::Copy::resize(std::size_t nf) {
  x.resize(nf);
  u.resize(nf);
  p.resize(nf);
  n.resize(nf);
  id.resize(nf);
}

FluidBookkeeping::FluidBookkeeping(Context& ctx, ParticleSet& ps)
    : ctx_(ctx),
      ps_(ps),
      snapshot_(ctx.space()),
      scratch_(ctx.space()),
      keep_(ctx.space()),
      slot_(ctx.space()),
      map_(ctx.space()),
      info_(3, ctx.space()) {}

// New fluid row k takes old row map[k] (compaction or reordering).
void FluidBookkeeping::gather(const std::uint32_t* map, std::size_t count) {
  scratch_.resize(count);
  const auto first = static_cast<std::uint32_t>(ps_.fluid_begin());
  detail::parallel_for(ctx_, count,
                       detail::GatherFluidOp{map, first, ps_.position.data(), ps_.velocity.data(), ps_.pressure.data(),
                                             ps_.number_density.data(), ps_.id.data(), scratch_.x.data(),
                                             scratch_.u.data(), scratch_.p.data(), scratch_.n.data(),
                                             scratch_.id.data()});
  const MemorySpace sp = ctx_.space();
  copy_range(ps_.position.data() + first, scratch_.x.data(), count, sp, ctx_.stream());
  copy_range(ps_.velocity.data() + first, scratch_.u.data(), count, sp, ctx_.stream());
  copy_range(ps_.pressure.data() + first, scratch_.p.data(), count, sp, ctx_.stream());
  copy_range(ps_.number_density.data() + first, scratch_.n.data(), count, sp, ctx_.stream());
  copy_range(ps_.id.data() + first, scratch_.id.data(), count, sp, ctx_.stream());
}

// Compacts the fluid rows to those `op` keeps (op writes keep[r] for row r).
template <class KeepOp>
std::size_t FluidBookkeeping::remove_unkept(const KeepOp& op_in) {
  const auto n = static_cast<std::uint32_t>(ps_.fluid_count());
  if (n == 0) return 0;
  keep_.resize(n);
  slot_.resize(n);
  map_.resize(n);
  KeepOp op = op_in;
  op.x = ps_.position.data();
  op.first = static_cast<std::uint32_t>(ps_.fluid_begin());
  op.keep = keep_.data();
  detail::parallel_for(ctx_, n, op);
  const std::uint32_t kept = detail::exclusive_scan(ctx_, keep_.data(), slot_.data(), n);
  if (kept == n) return 0;
  detail::parallel_for(ctx_, n, detail::ScatterKeptOp{keep_.data(), slot_.data(), map_.data()});
  gather(map_.data(), kept);
  ps_.truncate_fluid(kept);
  return n - kept;
}

void FluidBookkeeping::remove_outside(const Aabb& domain) {
  if (!sinks_.empty()) {
    detail::KeepOutsideSinksOp op{};
    op.boxes = static_cast<int>(sinks_.size());
    for (std::size_t b = 0; b < sinks_.size(); ++b) op.lo[b] = sinks_[b].box.min, op.hi[b] = sinks_[b].box.max;
    const std::size_t n = remove_unkept(op);
    drained_ += n;
    removed_ += n;
  }
  removed_ += remove_unkept(detail::KeepInsideOp{nullptr, 0, domain.min, domain.max, nullptr});
}

void FluidBookkeeping::set_sources(const Scene& scene, std::int64_t steps_taken) {
  FGN_EXPECTS(scene.sinks.size() <= detail::KeepOutsideSinksOp::max_boxes, "at most ",
              detail::KeepOutsideSinksOp::max_boxes, " sinks");
  sinks_ = scene.sinks;
  schedule_.reset();
  layers_.clear();
  if (scene.emitters.empty()) return;
  // New particles take the ids after the initial state's (a resumed run's set has changed since).
  const std::size_t first_id = steps_taken == 0 ? ps_.size() : build_particles(scene).size();
  schedule_ = std::make_unique<EmitterSchedule>(scene, first_id, steps_taken);
  for (std::size_t s = 0; s < schedule_->sources(); ++s) {
    Buffer<Vec3> layer(ctx_.space());
    layer.copy_from_host(schedule_->layer(s).data(), schedule_->layer(s).size(), ctx_.stream());
    layers_.push_back(std::move(layer));
  }
  ctx_.synchronize();
}

void FluidBookkeeping::emit_due(std::int64_t steps) {
  for (const EmitterSchedule::Release& r : schedule_->advance(steps)) {
    const std::size_t count = schedule_->layer(r.source).size();
    const auto first = static_cast<std::uint32_t>(ps_.size());
    ps_.append_fluid(count, ctx_.stream());
    detail::parallel_for(ctx_, count,
                         detail::EmitOp{layers_[r.source].data(), r.shift, schedule_->velocity(r.source), first, r.id0,
                                        ps_.position.data(), ps_.velocity.data(), ps_.pressure.data(),
                                        ps_.number_density.data(), ps_.id.data(), ps_.kind.data()});
  }
}

void FluidBookkeeping::force_inflow(std::int64_t steps) {
  std::vector<const Vec3*> layers;
  for (const Buffer<Vec3>& l : layers_) layers.push_back(l.data());
  detail::ForceInflowOp op = schedule_->inflow(steps, layers);
  op.id = ps_.id.data();
  op.x = ps_.position.data();
  op.u = ps_.velocity.data();
  op.first = static_cast<std::uint32_t>(ps_.fluid_begin());
  if (op.layers > 0 && ps_.fluid_count() > 0) detail::parallel_for(ctx_, ps_.fluid_count(), op);
}

void FluidBookkeeping::begin_step(std::int64_t steps, const Aabb& domain, CellGrid& fluid_grid) {
  if (steps > 0 && steps % removal_every == 0) remove_outside(domain);
  if (schedule_) {
    emit_due(steps);
    force_inflow(steps);
  }
  if (steps % reorder_every == 0 && ps_.fluid_count() > 1) {
    const auto first = static_cast<std::uint32_t>(ps_.fluid_begin());
    fluid_grid.bin_async(ctx_, Span<const Vec3>(ps_.position.data() + first, ps_.fluid_count()), first);
    gather(fluid_grid.sorted_order().data(), ps_.fluid_count());
  }
  const std::size_t n = ps_.fluid_count(), first = ps_.fluid_begin();
  snapshot_.resize(n);
  const MemorySpace sp = ctx_.space();
  copy_range(snapshot_.x.data(), ps_.position.data() + first, n, sp, ctx_.stream());
  copy_range(snapshot_.u.data(), ps_.velocity.data() + first, n, sp, ctx_.stream());
  copy_range(snapshot_.p.data(), ps_.pressure.data() + first, n, sp, ctx_.stream());
  copy_range(snapshot_.n.data(), ps_.number_density.data() + first, n, sp, ctx_.stream());
  copy_range(snapshot_.id.data(), ps_.id.data() + first, n, sp, ctx_.stream());
}

void FluidBookkeeping::restore() {
  const std::size_t n = ps_.fluid_count(), first = ps_.fluid_begin();
  const MemorySpace sp = ctx_.space();
  copy_range(ps_.position.data() + first, snapshot_.x.data(), n, sp, ctx_.stream());
  copy_range(ps_.velocity.data() + first, snapshot_.u.data(), n, sp, ctx_.stream());
  copy_range(ps_.pressure.data() + first, snapshot_.p.data(), n, sp, ctx_.stream());
  copy_range(ps_.number_density.data() + first, snapshot_.n.data(), n, sp, ctx_.stream());
  copy_range(ps_.id.data() + first, snapshot_.id.data(), n, sp, ctx_.stream());
  ctx_.synchronize();
}

std::optional<detail::ContainOp> FluidBookkeeping::container_walls(const Scene& scene) {
  const Container& c = scene.container;
  if (!c.present || c.motion.moves()) return std::nullopt;
  detail::ContainOp op{};
  op.lo = c.interior.min;
  op.hi = c.interior.max;
  op.margin = 0.5f * scene.physics.l0;  // the stress suite's "through a wall" (fgn/stress.hpp)
  op.band = (static_cast<float>(c.wall_layers + c.dummy_layers) + 0.5f) * scene.physics.l0;
  op.open_top = c.open_top;
  return op;
}

void FluidBookkeeping::set_container(const Scene& scene) { walls_ = container_walls(scene); }

void FluidBookkeeping::health_async() {
  if (walls_) {
    detail::ContainOp op = *walls_;
    op.x = ps_.position.data();
    op.u = ps_.velocity.data();
    op.first = static_cast<std::uint32_t>(ps_.fluid_begin());
    detail::parallel_count(ctx_, ps_.fluid_count(), op, info_.data() + 2);
  }
  detail::parallel_max(ctx_, ps_.fluid_count(),
                       detail::HealthOp{ps_.position.data(), ps_.velocity.data(),
                                        static_cast<std::uint32_t>(ps_.fluid_begin())},
                       reinterpret_cast<float*>(info_.data()));
}

float FluidBookkeeping::read_health(std::uint32_t* extra) {
  const std::size_t words = walls_ ? 3 : 2;  // [2]: the walls' count, written only when they are kept
  auto* staged = static_cast<std::uint32_t*>(ctx_.host_staging(words * sizeof(std::uint32_t)));
  detail::copy_bytes(staged, MemorySpace::host, info_.data(), ctx_.space(), words * sizeof(std::uint32_t), ctx_.stream());
  ctx_.synchronize();
  if (extra) *extra = staged[1];
  contained_last_ = walls_ ? staged[2] : 0u;
  return float_from_bits(staged[0]);
}

void FluidBookkeeping::check(float max_speed, float limit, std::int64_t step, float dt, const char* solver) {
  clamped_last_ = 0;
  if (std::isfinite(max_speed) && max_speed <= limit) return;
  if (guard_ && std::isfinite(max_speed)) {
    detail::parallel_count(ctx_, ps_.fluid_count(),
                           detail::ClampSpeedOp{ps_.velocity.data(), static_cast<std::uint32_t>(ps_.fluid_begin()), limit},
                           info_.data());
    detail::copy_bytes(&clamped_last_, MemorySpace::host, info_.data(), ctx_.space(), sizeof(std::uint32_t),
                       ctx_.stream());
    ctx_.synchronize();
    return;
  }
  restore();
  if (!std::isfinite(max_speed))
    throw SimulationError(detail::concat(solver, " step ", step, " (t = ", step * dt,
                                         " s) produced a non-finite position or velocity; the state of step ",
                                         step - 1, " is kept"),
                          step);
  throw SimulationError(detail::concat(solver, " step ", step, " (t = ", step * dt, " s): a particle reached ",
                                       max_speed, " m/s, above solver.max_speed = ", limit,
                                       " m/s (the run is unstable); the state of step ", step - 1, " is kept"),
                        step);
}

}  // namespace fgn
