#include "moving_boundary.hpp"

#include "fgn/detail/parallel.hpp"
#include "fgn/detail/particle_ops.hpp"
#include "fgn/error.hpp"

#include <vector>

FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::MoveBoundaryOp)

namespace fgn {

static_assert(detail::MoveBoundaryOp::max_bodies == static_cast<int>(max_moving_bodies));

MovingBoundary::MovingBoundary(Context& ctx, const Scene& scene, const ParticleSet& ps)
    : MovingBoundary(ctx, scene, ps.boundary_count()) {}

MovingBoundary::MovingBoundary(Context& ctx, const Scene& scene, std::size_t boundary_count)
    : motions_(moving_bodies(scene)), reference_(ctx.space()), body_(ctx.space()) {
  if (motions_.empty()) return;
  const BoundaryBodies bodies = build_boundary_bodies(scene);
  if (bodies.position.size() != boundary_count)
    throw Error(detail::concat(scene.origin(),
                               ": moving boundaries: the particle set has ", boundary_count,
                               " boundary particles, the scene builds ", bodies.position.size()));
  reference_.copy_from_host(bodies.position.data(), bodies.position.size());
  body_.copy_from_host(bodies.body.data(), bodies.body.size());
}

MovingBoundary::MovingBoundary(Context& ctx, const Scene& scene, const BoundaryBodies& bodies,
                               Span<const std::uint32_t> ids)
    : motions_(moving_bodies(scene)), reference_(ctx.space()), body_(ctx.space()) {
  if (motions_.empty()) return;
  std::vector<Vec3> reference(ids.size());
  std::vector<std::uint8_t> body(ids.size());
  for (std::size_t k = 0; k < ids.size(); ++k) {
    FGN_EXPECTS(ids[k] < bodies.position.size(), "moving boundaries: boundary particle ", ids[k], " of a share; the scene builds ",
                bodies.position.size());
    reference[k] = bodies.position[ids[k]];
    body[k] = bodies.body[ids[k]];
  }
  reference_.copy_from_host(reference.data(), reference.size());
  body_.copy_from_host(body.data(), body.size());
}

void MovingBoundary::place(Context& ctx, ParticleSet& ps, double t) const {
  place(ctx, ps.position.data(), ps.velocity.data(), t);
}

void MovingBoundary::place(Context& ctx, Vec3* x, Vec3* u, double t) const {
  if (motions_.empty()) return;
  detail::MoveBoundaryOp op{};
  op.reference = reference_.data();
  op.body = body_.data();
  op.x = x;
  op.u = u;
  for (std::size_t b = 0; b < motions_.size(); ++b) op.pose[b] = motion_pose(motions_[b], t);
  detail::parallel_for(ctx, static_cast<std::uint32_t>(reference_.size()), op);
}

}  // namespace fgn
