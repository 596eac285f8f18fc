// Moving boundaries for both solvers: the particles of the scene's moving bodies placed at a time,
// from where the scene builds them (include/fgn/motion.hpp). Private to host/.
#pragma once

#include <cstdint>
#include <vector>

#include "fgn/buffer.hpp"
#include "fgn/context.hpp"
#include "fgn/motion.hpp"
#include "fgn/particles.hpp"
#include "fgn/scene.hpp"

namespace fgn {

class MovingBoundary {
 public:
  // Nothing to do (active() false) for a scene without moving bodies. Otherwise the scene's boundary
  // is built again to find each particle's body; fgn::Error when the particle set's boundary is not
  // the scene's (a different count).
  MovingBoundary(Context& ctx, const Scene& scene, const ParticleSet& ps);
  // Nothing to do, until one of the others is assigned.
  explicit MovingBoundary(Context& ctx) : reference_(ctx.space()), body_(ctx.space()) {}
  // The same for `boundary_count` boundary particles held elsewhere (the scene's boundary, in its
  // order: a distributed run's copy of it on every rank).
  MovingBoundary(Context& ctx, const Scene& scene, std::size_t boundary_count);
  // For a share of the scene's boundary: particle k is the scene's boundary particle ids[k] of
  // `bodies` (build_boundary_bodies(scene)); fgn::Error for an id past the scene's boundary.
  MovingBoundary(Context& ctx, const Scene& scene, const BoundaryBodies& bodies, Span<const std::uint32_t> ids);
  bool active() const { return !motions_.empty(); }
  // Places the moving bodies' particles of ps at time t (s), with their velocities (enqueued).
  void place(Context& ctx, ParticleSet& ps, double t) const;
  // The same on the boundary's positions x and velocities u (boundary_count each, in ctx's memory).
  void place(Context& ctx, Vec3* x, Vec3* u, double t) const;

 private:
  std::vector<Motion> motions_;
  Buffer<Vec3> reference_;
  Buffer<std::uint8_t> body_;
};

}  // namespace fgn
