#include "moving_boundary.hpp"

#include "fgn/detail/parallel.hpp"
#include "fgn/detail/particle_ops.hpp"
#include "fgn/error.hpp"

FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::MoveBoundaryOp)

namespace fgn {

static_assert(detail::MoveBoundaryOp::max_bodies == static_cast<int>(max_moving_bodies));

MovingBoundary::MovingBoundary(Context& ctx, const Scene& scene, const ParticleSet& ps)
    : motions_(moving_bodies(scene)), reference_(ctx.space()), body_(ctx.space()) {
  if (motions_.empty()) return;
  const BoundaryBodies bodies = build_boundary_bodies(scene);
  if (bodies.position.size() != ps.boundary_count())
    throw Error(detail::concat(scene.source.empty() ? scene.name : scene.source,
                               ": moving boundaries: the particle set has ", ps.boundary_count(),
                               " boundary particles, the scene builds ", bodies.position.size()));
  reference_.copy_from_host(bodies.position.data(), bodies.position.size());
  body_.copy_from_host(bodies.body.data(), bodies.body.size());
}

void MovingBoundary::place(Context& ctx, ParticleSet& ps, double t) const {
  if (motions_.empty()) return;
  detail::MoveBoundaryOp op{};
  op.reference = reference_.data();
  op.body = body_.data();
  op.x = ps.position.data();
  op.u = ps.velocity.data();
  for (std::size_t b = 0; b < motions_.size(); ++b) op.pose[b] = motion_pose(motions_[b], t);
  detail::parallel_for(ctx, static_cast<std::uint32_t>(ps.boundary_count()), op);
}

}  // namespace fgn
