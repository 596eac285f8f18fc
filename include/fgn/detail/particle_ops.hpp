// Operations on the fluid part of a particle set shared by the solvers: health check, removal of
// particles that left the domain or entered a sink, reordering by cell, inflow from emitters, the
// container's walls kept. Fluid row r ↔ particle first + r.
#pragma once

#include <cmath>
#include <cstdint>

#include "fgn/config.hpp"
#include "fgn/motion.hpp"
#include "fgn/particles.hpp"
#include "fgn/vec3.hpp"

namespace fgn::detail {

// Speed (m/s), or +inf when position or velocity is not finite: the maximum over particles flags NaN
// and runaways at once. A finite velocity whose square overflows reports the largest float.
struct HealthOp {
  const Vec3* x;
  const Vec3* u;
  std::uint32_t first;
  FGN_HD float operator()(std::uint32_t r) const {
    const Vec3 p = x[first + r], v = u[first + r];
    const bool finite = std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.z) && std::isfinite(v.x) &&
                        std::isfinite(v.y) && std::isfinite(v.z);
    if (!finite) return INFINITY;
    const float s2 = norm2(v);
    return std::isfinite(s2) ? std::sqrt(s2) : 3.402823466e38f;
  }
};

// keep[r] = 1 when fluid particle r is inside the closed box [lo, hi] (NaN positions are outside).
struct KeepInsideOp {
  const Vec3* x;
  std::uint32_t first;
  Vec3 lo, hi;
  std::uint32_t* keep;
  FGN_HD void operator()(std::uint32_t r) const {
    const Vec3 p = x[first + r];
    keep[r] = (p.x >= lo.x && p.x <= hi.x && p.y >= lo.y && p.y <= hi.y && p.z >= lo.z && p.z <= hi.z) ? 1u : 0u;
  }
};

// keep[r] = 0 when fluid particle r is inside one of the sink boxes (closed), else 1.
struct KeepOutsideSinksOp {
  static constexpr int max_boxes = 4;
  const Vec3* x;
  std::uint32_t first;
  Vec3 lo[max_boxes], hi[max_boxes];
  int boxes;
  std::uint32_t* keep;
  FGN_HD void operator()(std::uint32_t r) const {
    const Vec3 p = x[first + r];
    std::uint32_t k = 1;
    for (int b = 0; b < boxes; ++b)
      if (p.x >= lo[b].x && p.x <= hi[b].x && p.y >= lo[b].y && p.y <= hi[b].y && p.z >= lo[b].z && p.z <= hi[b].z) k = 0;
    keep[r] = k;
  }
};

// New particle first + r of an emitter layer: at layer[r] + shift with velocity v, no pressure, ids
// id0 + r.
struct EmitOp {
  const Vec3* layer;
  Vec3 shift, v;
  std::uint32_t first, id0;
  Vec3* x;
  Vec3* u;
  float* p;
  float* n;
  std::uint32_t* id;
  ParticleKind* kind;
  FGN_HD void operator()(std::uint32_t r) const {
    const std::uint32_t i = first + r;
    x[i] = layer[r] + shift;
    u[i] = v;
    p[i] = 0.f;
    n[i] = 0.f;
    id[i] = id0 + r;
    kind[i] = ParticleKind::fluid;
  }
};

// The inflow buffer: fluid rows whose id lies in one of the recent emitter layers listed are moved
// kinematically, to layer[id − id0] + shift at velocity v, so the newest layers push the inflow on
// like a piston.
struct ForceInflowOp {
  static constexpr int max_layers = 16;
  const std::uint32_t* id;
  Vec3* x;
  Vec3* u;
  std::uint32_t first;
  int layers;
  std::uint32_t id0[max_layers], count[max_layers];
  const Vec3* layer[max_layers];
  Vec3 shift[max_layers], v[max_layers];
  FGN_HD void operator()(std::uint32_t r) const {
    const std::uint32_t i = first + r, k = id[i];
    for (int l = 0; l < layers; ++l)
      if (k - id0[l] < count[l]) {  // unsigned: id0 ≤ k < id0 + count
        x[i] = layer[l][k - id0[l]] + shift[l];
        u[i] = v[l];
      }
  }
};

// map[slot[r]] = r for kept rows (slot = exclusive scan of keep): the stable compaction map.
struct ScatterKeptOp {
  const std::uint32_t* keep;
  const std::uint32_t* slot;
  std::uint32_t* map;
  FGN_HD void operator()(std::uint32_t r) const {
    if (keep[r]) map[slot[r]] = r;
  }
};

// New fluid row k takes old fluid row map[k] (compaction or reordering); writes to separate buffers.
struct GatherFluidOp {
  const std::uint32_t* map;
  std::uint32_t first;
  const Vec3* x_in;
  const Vec3* u_in;
  const float* p_in;
  const float* n_in;
  const std::uint32_t* id_in;
  Vec3* x_out;
  Vec3* u_out;
  float* p_out;
  float* n_out;
  std::uint32_t* id_out;
  FGN_HD void operator()(std::uint32_t k) const {
    const std::uint32_t i = first + map[k];
    x_out[k] = x_in[i];
    u_out[k] = u_in[i];
    p_out[k] = p_in[i];
    n_out[k] = n_in[i];
    id_out[k] = id_in[i];
  }
};

// Guard mode: a fluid particle faster than `limit` is slowed to it, its direction kept; 1 when it
// was (the scale is taken on the velocity divided by its largest component, so a speed whose square
// overflows is clamped too).
struct ClampSpeedOp {
  Vec3* u;
  std::uint32_t first;
  float limit;
  FGN_HD std::uint32_t operator()(std::uint32_t r) const {
    const Vec3 v = u[first + r];
    const float m = std::fmax(std::fabs(v.x), std::fmax(std::fabs(v.y), std::fabs(v.z)));
    if (!(m > 0.f)) return 0u;
    const Vec3 w = (1.f / m) * v;
    const float s = m * std::sqrt(norm2(w));
    if (!(s > limit)) return 0u;
    u[first + r] = (limit / std::sqrt(norm2(w))) * w;
    return 1u;
  }
};

// The container's walls kept: a fluid particle found inside a wall, more than `margin` past the
// interior [lo, hi] (the fluid region's faces) along an axis but within the wall and dummy layers
// (`band` past it on every axis; the side walls of an open top only below the interior's top), is
// put back on that face with its velocity into the wall removed; 1 when it was. A particle outside
// the layers' outer box (splashed over an open top, or beyond the walls) is left alone, as is every
// particle within the margin: the MPS gradient can push a particle into the wall layers, where the
// dummies' zero pressure lets nothing push it back (bench/RESULTS.md, the water fall's leak).
struct ContainOp {
  Vec3 lo, hi;
  float margin, band;
  bool open_top;
  Vec3* x;
  Vec3* u;
  std::uint32_t first;
  FGN_HD static bool put_back(float& p, float& v, float lo_face, float hi_face, float margin) {
    if (p < lo_face - margin) {
      p = lo_face;
      v = std::fmax(v, 0.f);
      return true;
    }
    if (p > hi_face + margin) {
      p = hi_face;
      v = std::fmin(v, 0.f);
      return true;
    }
    return false;
  }
  FGN_HD std::uint32_t operator()(std::uint32_t r) const {
    Vec3 p = x[first + r];
    const bool in_layers = p.x >= lo.x - band && p.x <= hi.x + band && p.y >= lo.y - band && p.y <= hi.y + band &&
                           p.z >= lo.z - band && (open_top || p.z <= hi.z + band);
    if (!in_layers) return 0u;  // NaN included
    Vec3 v = u[first + r];
    bool moved = false;
    if (!open_top || p.z < hi.z) {
      moved |= put_back(p.x, v.x, lo.x, hi.x, margin);
      moved |= put_back(p.y, v.y, lo.y, hi.y, margin);
    }
    moved |= put_back(p.z, v.z, lo.z, open_top ? INFINITY : hi.z, margin);
    if (!moved) return 0u;
    x[first + r] = p;
    u[first + r] = v;
    return 1u;
  }
};

// Moving boundaries: boundary particle r of moving body b = body[r] ≥ 1 is placed by pose[b − 1] from
// where the scene built it and takes the body's velocity there; static particles (b = 0) stay.
struct MoveBoundaryOp {
  static constexpr int max_bodies = 16;
  const Vec3* reference;
  const std::uint8_t* body;
  Vec3* x;
  Vec3* u;
  RigidPose pose[max_bodies];
  FGN_HD void operator()(std::uint32_t r) const {
    const std::uint32_t b = body[r];
    if (b == 0) return;
    const RigidPose& p = pose[b - 1];
    const Vec3 at = p.place(reference[r]);
    x[r] = at;
    u[r] = p.velocity_at(at);
  }
};

// 1 for each set flag (counts pressure unknowns and the like).
struct FlagCountOp {
  const std::uint8_t* flags;
  FGN_HD std::uint32_t operator()(std::uint32_t r) const { return flags[r] ? 1u : 0u; }
};

}  // namespace fgn::detail
