#include "fluid_bookkeeping.hpp"

#include <cmath>

#include "fgn/detail/parallel.hpp"
#include "fgn/detail/particle_ops.hpp"
#include "fgn/detail/primitives.hpp"
#include "fgn/mps.hpp"

FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::KeepInsideOp)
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

void FluidBookkeeping::remove_outside(const Aabb& domain) {
  const auto n = static_cast<std::uint32_t>(ps_.fluid_count());
  if (n == 0) return;
  keep_.resize(n);
  slot_.resize(n);
  map_.resize(n);
  const auto first = static_cast<std::uint32_t>(ps_.fluid_begin());
  detail::parallel_for(ctx_, n, detail::KeepInsideOp{ps_.position.data(), first, domain.min, domain.max, keep_.data()});
  const std::uint32_t kept = detail::exclusive_scan(ctx_, keep_.data(), slot_.data(), n);
  if (kept == n) return;
  detail::parallel_for(ctx_, n, detail::ScatterKeptOp{keep_.data(), slot_.data(), map_.data()});
  gather(map_.data(), kept);
  ps_.truncate_fluid(kept);
  removed_ += n - kept;
}

void FluidBookkeeping::begin_step(std::int64_t steps, const Aabb& domain, CellGrid& fluid_grid) {
  if (steps > 0 && steps % removal_every == 0) remove_outside(domain);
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
