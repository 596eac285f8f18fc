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
      info_(2, ctx.space()) {}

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
  FGN_EXPECTS(scene.emitters.size() * inflow_buffer_layers <= detail::ForceInflowOp::max_layers, "at most ",
              detail::ForceInflowOp::max_layers / inflow_buffer_layers, " emitters");
  sinks_ = scene.sinks;
  l0_ = scene.physics.l0;
  dt_ = scene.physics.dt;
  sources_.clear();
  emitted_ = 0;
  if (scene.emitters.empty()) return;
  next_id_ = steps_taken == 0 ? ps_.size() : build_particles(scene).size();
  for (const Emitter& e : scene.emitters) {
    Source s{e, Buffer<Vec3>(ctx_.space()), 0, {}};
    const std::vector<Vec3> layer = emitter_layer(e, l0_);
    s.layer.copy_from_host(layer.data(), layer.size(), ctx_.stream());
    s.layer_size = layer.size();
    sources_.push_back(std::move(s));
  }
  // A resumed run replays the schedule of the steps before it (ids and the inflow buffer).
  for (std::int64_t step = 0; step < steps_taken; ++step) emit_due(step, false);
  ctx_.synchronize();
}

// Layer k of an emitter leaves its plane at t_k = start + k l0/|v|; at the step's start time t it is
// (t − t_k) |v| downstream, so layers due within one step are spaced l0 apart as the inflow is.
// fill: append its particles (else only the bookkeeping, when a resumed run replays the schedule).
void FluidBookkeeping::let_out(Source& s, std::int64_t k, std::int64_t steps, bool fill) {
  const double per_layer = static_cast<double>(l0_) / static_cast<double>(norm(s.emitter.velocity));
  const double t_k = s.emitter.start + static_cast<double>(k) * per_layer;
  if (fill) {
    const auto first = static_cast<std::uint32_t>(ps_.size());
    ps_.append_fluid(s.layer_size, ctx_.stream());
    const Vec3 shift = static_cast<float>(static_cast<double>(steps) * dt_ - t_k) * s.emitter.velocity;
    detail::parallel_for(ctx_, s.layer_size,
                         detail::EmitOp{s.layer.data(), shift, s.emitter.velocity, first,
                                        static_cast<std::uint32_t>(next_id_), ps_.position.data(), ps_.velocity.data(),
                                        ps_.pressure.data(), ps_.number_density.data(), ps_.id.data(),
                                        ps_.kind.data()});
  }
  s.recent.push_back({static_cast<std::uint32_t>(next_id_), t_k});
  if (s.recent.size() > static_cast<std::size_t>(inflow_buffer_layers)) s.recent.erase(s.recent.begin());
  next_id_ += s.layer_size;
  emitted_ += s.layer_size;
}

void FluidBookkeeping::emit_due(std::int64_t steps, bool fill) {
  const double t = static_cast<double>(steps) * dt_, t_prev = static_cast<double>(steps - 1) * dt_;
  for (Source& s : sources_) {
    const std::int64_t before = steps > 0 ? emitter_layers_by(s.emitter, l0_, t_prev) : 0;
    const std::int64_t now = emitter_layers_by(s.emitter, l0_, t);
    for (std::int64_t k = before; k < now; ++k) let_out(s, k, steps, fill);
  }
}

void FluidBookkeeping::force_inflow(std::int64_t steps) {
  detail::ForceInflowOp op{};
  op.id = ps_.id.data();
  op.x = ps_.position.data();
  op.u = ps_.velocity.data();
  op.first = static_cast<std::uint32_t>(ps_.fluid_begin());
  const double t = static_cast<double>(steps) * dt_;
  for (const Source& s : sources_)
    for (const Layer& l : s.recent) {
      op.id0[op.layers] = l.id0;
      op.count[op.layers] = static_cast<std::uint32_t>(s.layer_size);
      op.layer[op.layers] = s.layer.data();
      op.shift[op.layers] = static_cast<float>(t - l.time) * s.emitter.velocity;
      op.v[op.layers] = s.emitter.velocity;
      ++op.layers;
    }
  if (op.layers > 0 && ps_.fluid_count() > 0) detail::parallel_for(ctx_, ps_.fluid_count(), op);
}

void FluidBookkeeping::begin_step(std::int64_t steps, const Aabb& domain, CellGrid& fluid_grid) {
  if (steps > 0 && steps % removal_every == 0) remove_outside(domain);
  if (!sources_.empty()) {
    emit_due(steps, true);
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

void FluidBookkeeping::health_async() {
  detail::parallel_max(ctx_, ps_.fluid_count(),
                       detail::HealthOp{ps_.position.data(), ps_.velocity.data(),
                                        static_cast<std::uint32_t>(ps_.fluid_begin())},
                       reinterpret_cast<float*>(info_.data()));
}

float FluidBookkeeping::read_health(std::uint32_t* extra) {
  auto* staged = static_cast<std::uint32_t*>(ctx_.host_staging(2 * sizeof(std::uint32_t)));
  detail::copy_bytes(staged, MemorySpace::host, info_.data(), ctx_.space(), 2 * sizeof(std::uint32_t), ctx_.stream());
  ctx_.synchronize();
  if (extra) *extra = staged[1];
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
    clamped_total_ += clamped_last_;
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
