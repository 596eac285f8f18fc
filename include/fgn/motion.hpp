// Moving boundaries: the prescribed rigid motion of a container or an obstacle
// (docs/scene_format.md, "Moving boundaries").
//
// A body's particles are placed where the scene builds them at t = 0 and move rigidly: the particle
// built at p₀ is at x(t) = c + d(t) + R(t) (p₀ − c) with velocity v(t) = d′(t) + ω(t) × (x − c − d(t)),
// d(t) the translation, R(t) the rotation by θ(t) about the unit axis a through the pivot c (the
// pivot travels with the translation), ω = θ′ a. Every motion starts at rest where the scene puts
// the body: d = 0 and θ = 0 for t ≤ start.
//
//   translation, one of
//     path:        keyframes (t_k, d_k), t_k increasing, d_0 = 0; d linear between keyframes, d_0
//                  before the first and the last d_k after the last one;
//     oscillation: d(t) = A sin(2π (t − start)/T) on [start, end];
//   rotation, one of
//     angular_velocity ω₀ (rad/s):             θ(t) = ω₀ (t − start) on [start, end];
//     amplitude θ_A (degrees) and period T_r:  θ(t) = θ_A sin(2π (t − start)/T_r) on [start, end];
//   after `end` the oscillation and rotation hold their pose at `end`, at rest.
// Velocities are the right derivatives (at a path keyframe, the next segment's slope).
#pragma once

#include <array>
#include <cstdint>
#include <vector>

#include "fgn/config.hpp"
#include "fgn/vec3.hpp"

namespace fgn {

struct Motion {
  enum class Translation { none, path, oscillation } translation = Translation::none;
  std::vector<std::array<double, 4>> path;  // (t, dx, dy, dz) per keyframe: s, m
  std::array<double, 3> amplitude{};        // oscillation, m
  double period = 0;                        // oscillation, s
  enum class Rotation { none, steady, oscillation } rotation = Rotation::none;
  std::array<double, 3> axis{0, 0, 1};      // unit vector
  std::array<double, 3> pivot{};            // m
  double angular_velocity = 0;              // steady, rad/s
  double amplitude_deg = 0;                 // oscillation, degrees
  double rotation_period = 0;               // oscillation, s
  double start = 0, end = 1e300;            // s: oscillation and rotation run in [start, end]
  bool moves() const { return translation != Translation::none || rotation != Rotation::none; }
};

// A body's pose at one time, in the form the particle update uses (single precision).
struct RigidPose {
  float rotation[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};  // row-major R
  Vec3 pivot{};   // c (zero when the body does not rotate, so a translation is added exactly)
  Vec3 offset{};  // d(t)
  Vec3 velocity{};          // d′(t)
  Vec3 angular_velocity{};  // ω(t)

  // Where the particle built at p0 is.
  FGN_HD Vec3 place(Vec3 p0) const {
    const Vec3 q = p0 - pivot;
    const Vec3 rq{rotation[0] * q.x + rotation[1] * q.y + rotation[2] * q.z,
                  rotation[3] * q.x + rotation[4] * q.y + rotation[5] * q.z,
                  rotation[6] * q.x + rotation[7] * q.y + rotation[8] * q.z};
    return (pivot + offset) + rq;
  }
  // The inverse: where the body's point now at x was built (Rᵀ applied).
  FGN_HD Vec3 to_body(Vec3 x) const {
    const Vec3 q = x - (pivot + offset);
    return pivot + Vec3{rotation[0] * q.x + rotation[3] * q.y + rotation[6] * q.z,
                        rotation[1] * q.x + rotation[4] * q.y + rotation[7] * q.z,
                        rotation[2] * q.x + rotation[5] * q.y + rotation[8] * q.z};
  }
  // The velocity of the body's point at x.
  FGN_HD Vec3 velocity_at(Vec3 x) const {
    const Vec3 r = x - (pivot + offset);
    const Vec3 w = angular_velocity;
    return velocity + Vec3{w.y * r.z - w.z * r.y, w.z * r.x - w.x * r.z, w.x * r.y - w.y * r.x};
  }
};

// The pose at time t (computed in double precision, then rounded).
RigidPose motion_pose(const Motion& m, double t);

// The axis-aligned box holding every point of [lo, hi] at every time (every motion is bounded: a
// path holds its last keyframe, an oscillation stays within its amplitude; conservative for
// rotations: the box of the circles the box's corners travel on).
void swept_bounds(const Motion& m, Vec3& lo, Vec3& hi);

}  // namespace fgn
