// Scene geometry → particles: the container, the obstacles and the fluid blocks on one lattice of
// spacing l0, layered into wall and dummy particles by depth (docs/scene_format.md, "Geometry").
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <memory>
#include <optional>
#include <random>
#include <string>
#include <unordered_map>
#include <vector>

#include "fgn/context.hpp"
#include "fgn/error.hpp"
#include "fgn/mesh.hpp"
#include "fgn/neighbor_search.hpp"
#include "fgn/scene.hpp"

namespace fgn {
namespace {

// Tolerance of every lattice comparison, in units of l0: faces on half-lattice positions are then
// unambiguous, and a depth of 0.99999 l0 from rounding counts as 1 l0.
constexpr double lattice_tolerance = 1e-4;
// No shape may ask for more lattice points than this (a typo such as l0 = 0.0005 would otherwise
// fill the memory before any message); far above every real scene.
constexpr double max_shape_points = 2147483648.0;  // 2^31
constexpr double pi = 3.14159265358979323846;

struct Index3 {
  std::int64_t i = 0, j = 0, k = 0;
  bool operator==(const Index3& o) const { return i == o.i && j == o.j && k == o.k; }
};
struct Index3Hash {
  std::size_t operator()(const Index3& n) const {
    std::uint64_t h = static_cast<std::uint64_t>(n.i) * 0x9E3779B97F4A7C15ull;
    h ^= static_cast<std::uint64_t>(n.j) + 0x7F4A7C159E3779B9ull + (h << 6) + (h >> 2);
    h ^= static_cast<std::uint64_t>(n.k) + 0x94D049BB133111EBull + (h << 6) + (h >> 2);
    return static_cast<std::size_t>(h);
  }
};

// Inclusive range of lattice indices along one axis (empty when last < first).
struct IndexRange {
  std::int64_t first = 0, last = -1;
  bool contains(std::int64_t n) const { return n >= first && n <= last; }
  std::int64_t size() const { return last >= first ? last - first + 1 : 0; }
};

struct LatticeBox {
  std::array<IndexRange, 3> axis;
  bool empty() const { return axis[0].size() == 0 || axis[1].size() == 0 || axis[2].size() == 0; }
  double count() const {
    return static_cast<double>(axis[0].size()) * static_cast<double>(axis[1].size()) *
           static_cast<double>(axis[2].size());
  }
  bool contains(const Index3& n) const { return axis[0].contains(n.i) && axis[1].contains(n.j) && axis[2].contains(n.k); }
  // The box with `by` more lattice steps on each side (negative: shrunk); top_by for the +z side.
  LatticeBox grown(std::int64_t by, std::int64_t top_by) const {
    LatticeBox b = *this;
    for (auto& a : b.axis) {
      a.first -= by;
      a.last += by;
    }
    b.axis[2].last += top_by - by;
    return b;
  }
};

// Calls f(index) for every point of `outer` that is not in `hole`, z-major, then y, x fastest, in
// time proportional to the points visited (rows through the hole jump over it).
template <class F>
void for_each_point_outside(const LatticeBox& outer, const LatticeBox& hole, F&& f) {
  const bool has_hole = !hole.empty();
  for (std::int64_t k = outer.axis[2].first; k <= outer.axis[2].last; ++k)
    for (std::int64_t j = outer.axis[1].first; j <= outer.axis[1].last; ++j) {
      const bool row_in_hole = has_hole && hole.axis[1].contains(j) && hole.axis[2].contains(k);
      for (std::int64_t i = outer.axis[0].first; i <= outer.axis[0].last; ++i) {
        if (row_in_hole && hole.axis[0].contains(i)) {
          i = hole.axis[0].last;
          continue;
        }
        f(Index3{i, j, k});
      }
    }
}

// Layer of a point at depth s (m) below a surface: depths [0, l0) are layer 1, [l0, 2 l0) layer 2, …
// so lattice points at ½ l0, 1½ l0, … (below faces on half-lattice positions) get layers 1, 2, ….
int layer_of_depth(double s, double l0) { return static_cast<int>(std::floor(s / l0 + lattice_tolerance)) + 1; }

struct BoundaryPoint {
  Vec3 x;
  ParticleKind kind;
  int source;        // -1: container, j: obstacles[j]
  bool on_lattice;   // cylinder points are off the lattice
  Index3 index;      // lattice index (on_lattice only)
};

class SceneBuilder {
 public:
  explicit SceneBuilder(const Scene& s)
      : scene_(s),
        origin_(s.origin()),
        l0_(s.physics.l0),
        lattice_origin_{s.lattice_origin.x, s.lattice_origin.y, s.lattice_origin.z} {
    FGN_EXPECTS(s.physics.l0 > 0.f && std::isfinite(s.physics.l0), origin_, ": physics.l0: must be positive, got ",
                s.physics.l0);
  }

  HostParticles build() {
    build_boundary();
    HostParticles out;
    for (const BoundaryPoint& b : boundary_) out.push_back(b.x, Vec3{}, b.kind);
    if (!scene_.fluid.empty()) {
      bin_boundary();
      for (std::size_t i = 0; i < scene_.fluid.size(); ++i) add_fluid(i, out);
    }
    out.sort_by_kind();
    return out;
  }

  // The container's and the obstacles' particles, overlaps resolved, in build order.
  const std::vector<BoundaryPoint>& build_boundary() {
    obstacle_mesh_.resize(scene_.obstacles.size());
    if (scene_.container.present) add_container();
    for (std::size_t j = 0; j < scene_.obstacles.size(); ++j) add_obstacle(static_cast<int>(j));
    resolve_boundary_overlaps();
    return boundary_;
  }

 private:
  // --- lattice ------------------------------------------------------------------------------------

  [[noreturn]] void fail(const std::string& where, const std::string& what) const {
    throw Error(detail::concat(origin_, ": ", where, ": ", what));
  }

  double coordinate(std::int64_t n, int axis) const { return lattice_origin_[axis] + l0_ * static_cast<double>(n); }
  std::array<double, 3> exact(const Index3& n) const { return {coordinate(n.i, 0), coordinate(n.j, 1), coordinate(n.k, 2)}; }
  Vec3 position(const Index3& n) const {
    const auto p = exact(n);
    return {static_cast<float>(p[0]), static_cast<float>(p[1]), static_cast<float>(p[2])};
  }
  Index3 nearest_index(Vec3 x) const {
    return {std::llround((x.x - lattice_origin_[0]) / l0_), std::llround((x.y - lattice_origin_[1]) / l0_),
            std::llround((x.z - lattice_origin_[2]) / l0_)};
  }

  // Lattice step t of coordinate v on an axis, refusing absurd distances from lattice_origin.
  double steps(double v, int axis, const std::string& where) const {
    const double t = (v - lattice_origin_[axis]) / l0_;
    if (!(std::fabs(t) < 1e12))
      fail(where, detail::concat("lies ", t, " lattice steps (l0 = ", l0_, " m) from lattice_origin; is l0 right?"));
    return t;
  }

  // Lattice points inside [lo, hi) on one axis: lo − tol·l0 ≤ p < hi − tol·l0.
  IndexRange range(double lo, double hi, int axis, const std::string& where) const {
    IndexRange r;
    r.first = static_cast<std::int64_t>(std::ceil(steps(lo, axis, where) - lattice_tolerance));
    r.last = static_cast<std::int64_t>(std::ceil(steps(hi, axis, where) - lattice_tolerance)) - 1;
    return r;
  }
  LatticeBox box(const Aabb& b, const std::string& where) const {
    return {range(b.min.x, b.max.x, 0, where), range(b.min.y, b.max.y, 1, where), range(b.min.z, b.max.z, 2, where)};
  }
  // Every lattice index whose point could lie within `radius` of `c` (a superset; callers test).
  LatticeBox bounding_box(const std::array<double, 3>& c, double radius, const std::string& where) const {
    LatticeBox b;
    for (int a = 0; a < 3; ++a) {
      b.axis[a].first = static_cast<std::int64_t>(std::floor(steps(c[a] - radius, a, where)));
      b.axis[a].last = static_cast<std::int64_t>(std::ceil(steps(c[a] + radius, a, where)));
    }
    return b;
  }

  void check_budget(double points, const std::string& where) const {
    if (points > max_shape_points)
      fail(where, detail::concat("would hold about ", points, " lattice points (l0 = ", l0_,
                                 " m), more than this program accepts (2^31); is l0 right?"));
  }

  // Every lattice index whose point could lie within `grow` of the mesh's bounds.
  LatticeBox mesh_box(const MeshVolume& v, double grow, const std::string& where) const {
    LatticeBox b;
    for (int a = 0; a < 3; ++a) {
      b.axis[a].first = static_cast<std::int64_t>(std::floor(steps(v.lower()[a] - grow, a, where)));
      b.axis[a].last = static_cast<std::int64_t>(std::ceil(steps(v.upper()[a] + grow, a, where)));
    }
    return b;
  }

  // The mesh of `where`, placed and checked to be closed, ready for queries up to `reach`.
  std::unique_ptr<MeshVolume> placed_mesh(const MeshSpec& m, const std::string& where, double reach) const {
    try {
      TriangleMesh mesh = transformed(load_mesh(m.file), m.transform);
      check_closed_mesh(mesh, m.file);
      return std::make_unique<MeshVolume>(std::move(mesh), reach);
    } catch (const Error& e) {
      fail(where + ".mesh", e.what());
    }
  }

  // Calls f(index, inside) for every point of b, z-major, then y, x fastest; one crossing query per
  // row of x, so that the inside test of a point costs no more than a step along its row.
  template <class F>
  void for_each_point_of_mesh_box(const MeshVolume& v, const LatticeBox& b, F&& f) const {
    for (std::int64_t k = b.axis[2].first; k <= b.axis[2].last; ++k)
      for (std::int64_t j = b.axis[1].first; j <= b.axis[1].last; ++j) {
        const std::vector<double> xs = v.crossings(coordinate(j, 1), coordinate(k, 2));
        std::size_t below = 0;  // crossings at x <= the point's
        for (std::int64_t i = b.axis[0].first; i <= b.axis[0].last; ++i) {
          const double x = coordinate(i, 0);
          while (below < xs.size() && xs[below] <= x) ++below;
          f(Index3{i, j, k}, (xs.size() - below) % 2 == 1);
        }
      }
  }

  // "Closer than ½ l0" for overlaps, less the lattice tolerance, so a point at exactly ½ l0 (a fluid
  // lattice point on a cylinder's surface, ½ l0 from its outer ring) is never an overlap by rounding.
  float close_distance() const { return static_cast<float>(0.5 * l0_ * (1.0 - lattice_tolerance)); }

  static std::string format(Vec3 v) { return detail::concat("(", v.x, ", ", v.y, ", ", v.z, ")"); }
  static std::string obstacle_key(int j) { return detail::concat("obstacles[", j, "]"); }

  // --- boundary -----------------------------------------------------------------------------------

  void add_lattice_point(const Index3& n, int layer, int wall_layers, int source) {
    const ParticleKind kind = layer <= wall_layers ? ParticleKind::wall : ParticleKind::dummy;
    boundary_.push_back({position(n), kind, source, true, n});
  }

  // Points outside the interior, layered by the Chebyshev distance in lattice steps (open top: the
  // walls end at the interior's top and only the distance below the top counts).
  void add_container() {
    const Container& c = scene_.container;
    const LatticeBox in = box(c.interior, "container");
    if (in.empty()) fail("container", "the interior holds no lattice points (thinner than l0?)");
    const int layers = c.wall_layers + c.dummy_layers;
    const LatticeBox outer = in.grown(layers, c.open_top ? 0 : layers);
    check_budget(outer.count() - in.count(), "container");
    for_each_point_outside(outer, in, [&](const Index3& n) {
      std::int64_t d = 0;
      const std::int64_t idx[3] = {n.i, n.j, n.k};
      for (int a = 0; a < 3; ++a) d = std::max({d, in.axis[a].first - idx[a], idx[a] - in.axis[a].last});
      add_lattice_point(n, static_cast<int>(d), c.wall_layers, -1);
    });
  }

  void add_obstacle(int j) {
    const Obstacle& o = scene_.obstacles[static_cast<std::size_t>(j)];
    const std::string where = obstacle_key(j);
    const int layers = o.wall_layers + o.dummy_layers;
    const std::size_t before = boundary_.size();
    // The lattice extent used by the volume test of the fluid overlap check (box: the box; cylinder:
    // its levels on z).
    LatticeBox extent;
    if (o.shape == Obstacle::Shape::box) extent = box(o.box, where);
    if (o.shape == Obstacle::Shape::cylinder) extent.axis[2] = range(o.z_min, o.z_max, 2, where);
    obstacle_extent_.push_back(extent);
    switch (o.shape) {
      case Obstacle::Shape::box: {
        // Depth in lattice steps from the outermost included point, the same count on all six faces.
        const LatticeBox& b = extent;
        const LatticeBox hole = b.grown(-layers, -layers);
        check_budget(b.count() - (hole.empty() ? 0.0 : hole.count()), where);
        for_each_point_outside(b, hole, [&](const Index3& n) {
          std::int64_t d = layers + 1;
          const std::int64_t idx[3] = {n.i, n.j, n.k};
          for (int a = 0; a < 3; ++a) d = std::min({d, idx[a] - b.axis[a].first + 1, b.axis[a].last - idx[a] + 1});
          add_lattice_point(n, static_cast<int>(d), o.wall_layers, j);
        });
        break;
      }
      case Obstacle::Shape::sphere: {
        const std::array<double, 3> c{o.center.x, o.center.y, o.center.z};
        const LatticeBox b = bounding_box(c, o.radius, where);
        check_budget(b.count(), where);
        for_each_point_outside(b, LatticeBox{}, [&](const Index3& n) {
          const double r = distance(exact(n), c);
          if (!(r < o.radius)) return;
          const int layer = layer_of_depth(o.radius - r, l0_);
          if (layer <= layers) add_lattice_point(n, layer, o.wall_layers, j);
        });
        break;
      }
      case Obstacle::Shape::cylinder: add_cylinder(o, j); break;
      case Obstacle::Shape::mesh: {
        // Lattice points on the solid side of the surface, layered by their distance to it.
        obstacle_mesh_[static_cast<std::size_t>(j)] = placed_mesh(o.mesh, where, (layers + 1) * l0_);
        const MeshVolume& v = *obstacle_mesh_[static_cast<std::size_t>(j)];
        const LatticeBox b = mesh_box(v, o.outside ? (layers + 1) * l0_ : 0.0, where);
        check_budget(b.count(), where);
        for_each_point_of_mesh_box(v, b, [&](const Index3& n, bool inside) {
          if (inside == o.outside) return;
          const double d = v.distance(exact(n));
          if (!std::isfinite(d)) return;
          const int layer = layer_of_depth(d, l0_);
          if (layer <= layers) add_lattice_point(n, layer, o.wall_layers, j);
        });
        break;
      }
    }
    if (boundary_.size() == before) fail(where, "holds no lattice points (smaller than l0?)");
  }

  // Off-lattice like the reference's cylinders (reference §8): on every lattice level inside
  // [z_min, z_max), rings at r_k = radius − (k + ½) l0 with max(1, round(2π r_k / l0)) evenly spaced
  // points from angle 0, so the arc spacing is about l0; a centre point when the innermost ring
  // leaves a gap. Depth = min(radial depth, depth below the top, depth above the bottom), so the
  // caps are walls too and the core is hollow.
  void add_cylinder(const Obstacle& o, int j) {
    const std::string where = obstacle_key(j);
    const IndexRange levels = range(o.z_min, o.z_max, 2, where);
    std::vector<double> rings;
    for (int k = 0;; ++k) {
      const double r = o.radius - (k + 0.5) * l0_;
      if (!(r / l0_ > 0.25 + lattice_tolerance)) break;
      rings.push_back(r);
    }
    const bool centre = rings.empty() || rings.back() / l0_ > 0.5 + lattice_tolerance;
    double per_level = centre ? 1.0 : 0.0;
    for (double r : rings) per_level += std::max(1.0, std::round(2.0 * pi * r / l0_));
    check_budget(per_level * static_cast<double>(levels.size()), where);

    const int layers = o.wall_layers + o.dummy_layers;
    const auto add = [&](double x, double y, double z, int layer) {
      if (layer > layers) return;
      const ParticleKind kind = layer <= o.wall_layers ? ParticleKind::wall : ParticleKind::dummy;
      boundary_.push_back({Vec3{static_cast<float>(x), static_cast<float>(y), static_cast<float>(z)}, kind, j, false, {}});
    };
    for (std::int64_t kz = levels.first; kz <= levels.last; ++kz) {
      const int cap_layer = static_cast<int>(std::min(kz - levels.first + 1, levels.last - kz + 1));
      const double z = coordinate(kz, 2);
      for (std::size_t k = 0; k < rings.size(); ++k) {
        const int layer = std::min(static_cast<int>(k) + 1, cap_layer);
        const auto count = static_cast<int>(std::max(1.0, std::round(2.0 * pi * rings[k] / l0_)));
        for (int m = 0; m < count; ++m) {
          const double angle = 2.0 * pi * m / count;
          add(o.center.x + rings[k] * std::cos(angle), o.center.y + rings[k] * std::sin(angle), z, layer);
        }
      }
      if (centre) add(o.center.x, o.center.y, z, std::min(layer_of_depth(o.radius, l0_), cap_layer));
    }
  }

  // Where shapes meet (an obstacle through a wall, two obstacles touching): the same lattice point
  // is kept once, as wall if either shape made it wall. An off-lattice (cylinder) dummy point closer
  // than ½ l0 to a lattice boundary point is dropped (the lattice point already completes the
  // support there); cylinder wall points are kept, as their pressure matters.
  void resolve_boundary_overlaps() {
    std::unordered_map<Index3, std::size_t, Index3Hash> first;
    std::vector<char> keep(boundary_.size(), 1);
    for (std::size_t p = 0; p < boundary_.size(); ++p) {
      if (!boundary_[p].on_lattice) continue;
      const auto [it, inserted] = first.emplace(boundary_[p].index, p);
      if (inserted) continue;
      if (boundary_[p].kind == ParticleKind::wall) boundary_[it->second].kind = ParticleKind::wall;
      keep[p] = 0;
    }
    const float half = close_distance();
    const float half2 = half * half;
    for (std::size_t p = 0; p < boundary_.size(); ++p) {
      const BoundaryPoint& b = boundary_[p];
      if (b.on_lattice || b.kind != ParticleKind::dummy) continue;
      const auto it = first.find(nearest_index(b.x));
      if (it != first.end() && distance2(b.x, boundary_[it->second].x) < half2) keep[p] = 0;
    }
    std::size_t w = 0;
    for (std::size_t p = 0; p < boundary_.size(); ++p)
      if (keep[p]) boundary_[w++] = boundary_[p];
    boundary_.resize(w);
  }

  void bin_boundary() {
    if (boundary_.empty()) return;
    boundary_x_.reserve(boundary_.size());
    for (const BoundaryPoint& b : boundary_) boundary_x_.push_back(b.x);
    Vec3 lo = boundary_x_[0], hi = boundary_x_[0];
    for (const Vec3& x : boundary_x_) {
      lo = {std::min(lo.x, x.x), std::min(lo.y, x.y), std::min(lo.z, x.z)};
      hi = {std::max(hi.x, x.x), std::max(hi.y, x.y), std::max(hi.z, x.z)};
    }
    // Cells of ½ l0 over the boundary's box; capped near the point count so a sparse boundary (a big
    // tank) does not allocate a cell table far larger than its particles.
    grid_.set_spec(make_grid(lo, hi, close_distance(), std::max<std::size_t>(1024, 4 * boundary_x_.size())));
    grid_.bin_async(ctx_, Span<const Vec3>(boundary_x_.data(), boundary_x_.size()), 0);
  }

  // --- fluid --------------------------------------------------------------------------------------

  static double distance(const std::array<double, 3>& a, const std::array<double, 3>& b) {
    return std::sqrt((a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) + (a[2] - b[2]) * (a[2] - b[2]));
  }

  bool obstacle_contains(std::size_t j, const Index3& n) const {
    const Obstacle& o = scene_.obstacles[j];
    const LatticeBox& extent = obstacle_extent_[j];
    const auto p = exact(n);
    switch (o.shape) {
      case Obstacle::Shape::box: return extent.contains(n);
      case Obstacle::Shape::sphere: return distance(p, {o.center.x, o.center.y, o.center.z}) < o.radius;
      case Obstacle::Shape::cylinder: {
        const double dx = p[0] - o.center.x, dy = p[1] - o.center.y;
        return extent.axis[2].contains(n.k) && dx * dx + dy * dy < static_cast<double>(o.radius) * o.radius;
      }
      case Obstacle::Shape::mesh: return obstacle_mesh_[j]->contains(p) != o.outside;
    }
    return false;
  }

  std::vector<Index3> fluid_points(const FluidBlock& f, const std::string& where) const {
    std::vector<Index3> pts;
    if (f.shape == FluidBlock::Shape::box) {
      const LatticeBox b = box(f.box, where);
      if (!b.empty()) {
        check_budget(b.count(), where);
        pts.reserve(static_cast<std::size_t>(b.count()));
        for_each_point_outside(b, LatticeBox{}, [&](const Index3& n) { pts.push_back(n); });
      }
    } else if (f.shape == FluidBlock::Shape::sphere) {
      const std::array<double, 3> c{f.center.x, f.center.y, f.center.z};
      const LatticeBox b = bounding_box(c, f.radius, where);
      check_budget(b.count(), where);
      for_each_point_outside(b, LatticeBox{}, [&](const Index3& n) {
        if (distance(exact(n), c) < f.radius) pts.push_back(n);
      });
    } else {
      const std::unique_ptr<MeshVolume> v = placed_mesh(f.mesh, where, l0_);
      const LatticeBox b = mesh_box(*v, 0.0, where);
      check_budget(b.count(), where);
      for_each_point_of_mesh_box(*v, b, [&](const Index3& n, bool inside) {
        if (inside) pts.push_back(n);
      });
    }
    if (pts.empty()) fail(where, "holds no lattice points (smaller than l0?)");
    return pts;
  }

  void add_fluid(std::size_t i, HostParticles& out) {
    const FluidBlock& f = scene_.fluid[i];
    const std::string where = detail::concat("fluid[", i, "]");
    std::vector<Index3> pts = fluid_points(f, where);

    if (scene_.container.present) {
      const Container& c = scene_.container;
      const LatticeBox in = box(c.interior, "container");
      std::size_t outside = 0;
      const Index3* first = nullptr;
      for (const Index3& n : pts)
        if (!in.contains(n) && outside++ == 0) first = &n;
      if (outside > 0)
        fail(where, detail::concat(outside, " of its ", pts.size(), " lattice points lie outside the container interior (",
                                   "first at ", format(position(*first)), "; container.min ", format(c.interior.min),
                                   ", container.max ", format(c.interior.max), ")"));
    }

    cut_or_reject_obstacle_overlaps(f, where, pts);
    reject_fluid_overlaps(i, pts);

    if (scene_.domain) {
      const Aabb& d = *scene_.domain;
      for (const Index3& n : pts) {
        const Vec3 x = position(n);
        if (x.x < d.min.x || x.y < d.min.y || x.z < d.min.z || x.x > d.max.x || x.y > d.max.y || x.z > d.max.z)
          fail("domain", detail::concat("does not contain ", where, " (its point ", format(x), " lies outside [",
                                        format(d.min), ", ", format(d.max), "])"));
      }
    }

    const VelocitySpec& spec = f.velocity ? *f.velocity : scene_.initial_velocity;
    std::mt19937_64* rng = nullptr;
    std::mt19937_64 own;
    if (spec.type == VelocitySpec::Type::uniform_random) {
      if (f.velocity) {
        own.seed(spec.seed);
        rng = &own;
      } else {
        // One stream for all blocks that use the scene's initial_velocity, continued in particle order.
        if (!scene_rng_) scene_rng_.emplace(spec.seed);
        rng = &*scene_rng_;
      }
    }
    for (const Index3& n : pts) out.push_back(position(n), rng ? draw(spec, *rng) : spec.value, ParticleKind::fluid);
  }

  // A fluid point inside an obstacle's volume or closer than ½ l0 to any boundary particle overlaps:
  // cut when the block asks for it, else an error naming both.
  void cut_or_reject_obstacle_overlaps(const FluidBlock& f, const std::string& where, std::vector<Index3>& pts) {
    const int none = -2;
    std::vector<int> conflict(pts.size(), none);
    for (std::size_t p = 0; p < pts.size(); ++p)
      for (std::size_t j = 0; j < scene_.obstacles.size() && conflict[p] == none; ++j)
        if (obstacle_contains(j, pts[p])) conflict[p] = static_cast<int>(j);
    if (grid_.is_binned()) {
      std::vector<Vec3> x(pts.size());
      for (std::size_t p = 0; p < pts.size(); ++p) x[p] = position(pts[p]);
      find_neighbors(ctx_, {Span<const Vec3>(x.data(), x.size()), no_index}, close_distance(), {&grid_}, near_);
      const auto off = near_.offsets();
      const auto idx = near_.indices();
      for (std::size_t p = 0; p < pts.size(); ++p)
        if (conflict[p] == none && off[p + 1] > off[p]) conflict[p] = boundary_[idx[off[p]]].source;
    }
    std::size_t count = 0;
    std::size_t first = 0;
    for (std::size_t p = 0; p < pts.size(); ++p)
      if (conflict[p] != none && count++ == 0) first = p;
    if (count == 0) return;
    if (!f.cut_obstacles) {
      const int j = conflict[first];
      fail(where, detail::concat("overlaps ", j < 0 ? std::string("the container") : obstacle_key(j), ": ", count,
                                 " of its lattice points lie inside it or closer than 0.5 l0 to its particles (first at ",
                                 format(position(pts[first])), "); move the block or set ", where,
                                 ".cut_obstacles to true"));
    }
    std::size_t w = 0;
    for (std::size_t p = 0; p < pts.size(); ++p)
      if (conflict[p] == none) pts[w++] = pts[p];
    pts.resize(w);
    if (pts.empty()) fail(where, "lies entirely inside obstacles (cut_obstacles removed every point)");
  }

  // Two blocks on one lattice overlap exactly where they share lattice points (zero distance).
  void reject_fluid_overlaps(std::size_t i, const std::vector<Index3>& pts) {
    if (scene_.fluid.size() < 2) return;
    for (const Index3& n : pts) {
      const auto [it, inserted] = fluid_owner_.emplace(n, i);
      if (!inserted)
        fail(detail::concat("fluid[", i, "]"),
             detail::concat("overlaps fluid[", it->second, "] (both hold the lattice point ", format(position(n)), ")"));
    }
  }

  // Deterministic with every standard library (std::uniform_real_distribution is not specified
  // bit for bit): u = (next() >> 11)·2⁻⁵³ ∈ [0, 1), component = min + (max − min)·u, x then y then z.
  static Vec3 draw(const VelocitySpec& v, std::mt19937_64& rng) {
    const auto component = [&rng](float lo, float hi) {
      const double u = static_cast<double>(rng() >> 11) * 0x1.0p-53;
      float c = static_cast<float>(lo + (static_cast<double>(hi) - lo) * u);
      if (c >= hi && hi > lo) c = std::nextafter(hi, lo);  // rounding to float must not reach max
      return c;
    };
    const float x = component(v.min.x, v.max.x);
    const float y = component(v.min.y, v.max.y);
    const float z = component(v.min.z, v.max.z);
    return {x, y, z};
  }

  const Scene& scene_;
  std::string origin_;
  double l0_;
  std::array<double, 3> lattice_origin_;
  std::vector<BoundaryPoint> boundary_;
  std::vector<LatticeBox> obstacle_extent_;
  std::vector<std::unique_ptr<MeshVolume>> obstacle_mesh_;  // mesh obstacles (null for the others)
  std::vector<Vec3> boundary_x_;
  Context ctx_{Backend::cpu};
  CellGrid grid_{MemorySpace::host};
  NeighborList near_{MemorySpace::host};
  std::unordered_map<Index3, std::size_t, Index3Hash> fluid_owner_;
  std::optional<std::mt19937_64> scene_rng_;
};

}  // namespace

HostParticles build_particles(const Scene& scene) {
  if (scene.particles_file) {
    try {
      return load_npz_particles(*scene.particles_file);
    } catch (const Error& e) {
      throw Error(detail::concat(scene.origin(), ": particles_file: ", e.what()));
    }
  }
  return SceneBuilder(scene).build();
}

BoundaryBodies build_boundary_bodies(const Scene& scene) {
  BoundaryBodies out;
  if (scene.particles_file) return out;
  // Body of each source: -1 the container, j obstacles[j].
  std::vector<std::uint8_t> of_obstacle(scene.obstacles.size(), 0);
  std::uint8_t next = 1, of_container = 0;
  if (scene.container.present && scene.container.motion.moves()) of_container = next++;
  for (std::size_t j = 0; j < scene.obstacles.size(); ++j)
    if (scene.obstacles[j].motion.moves()) of_obstacle[j] = next++;
  SceneBuilder builder(scene);
  const std::vector<BoundaryPoint>& points = builder.build_boundary();
  // build_particles' order: dummy, then wall, each in build order (the stable sort by kind).
  for (ParticleKind kind : {ParticleKind::dummy, ParticleKind::wall})
    for (const BoundaryPoint& b : points)
      if (b.kind == kind) {
        out.position.push_back(b.x);
        out.kind.push_back(b.kind);
        out.body.push_back(b.source < 0 ? of_container : of_obstacle[static_cast<std::size_t>(b.source)]);
      }
  return out;
}

HostParticles boundary_at_time(const Scene& scene, const BoundaryBodies& bodies, double t) {
  std::vector<RigidPose> poses;
  for (const Motion& m : moving_bodies(scene)) poses.push_back(motion_pose(m, t));
  HostParticles out;
  out.reserve(bodies.position.size());
  for (std::size_t i = 0; i < bodies.position.size(); ++i) {
    if (bodies.body[i] == 0) {
      out.push_back(bodies.position[i], Vec3{}, bodies.kind[i]);
      continue;
    }
    const RigidPose& p = poses.at(bodies.body[i] - 1u);
    const Vec3 x = p.place(bodies.position[i]);
    out.push_back(x, p.velocity_at(x), bodies.kind[i]);
  }
  return out;
}

Aabb scene_domain(const Scene& scene, const HostParticles& particles) {
  if (scene.domain) return *scene.domain;
  const float inf = std::numeric_limits<float>::infinity();
  Vec3 lo{inf, inf, inf}, hi{-inf, -inf, -inf};
  const auto grow_to = [&](Vec3 x) {
    lo = {std::min(lo.x, x.x), std::min(lo.y, x.y), std::min(lo.z, x.z)};
    hi = {std::max(hi.x, x.x), std::max(hi.y, x.y), std::max(hi.z, x.z)};
  };
  for (std::size_t p = 0; p < particles.size(); ++p)
    if (particles.kind[p] != ParticleKind::fluid) grow_to(particles.position[p]);
  if (has_moving_boundaries(scene)) {
    // Each moving body's box, swept over its whole motion.
    const std::vector<Motion> motions = moving_bodies(scene);
    const BoundaryBodies bodies = build_boundary_bodies(scene);
    for (std::size_t b = 0; b < motions.size(); ++b) {
      Vec3 blo{inf, inf, inf}, bhi{-inf, -inf, -inf};
      for (std::size_t p = 0; p < bodies.body.size(); ++p)
        if (bodies.body[p] == b + 1) {
          const Vec3 x = bodies.position[p];
          blo = {std::min(blo.x, x.x), std::min(blo.y, x.y), std::min(blo.z, x.z)};
          bhi = {std::max(bhi.x, x.x), std::max(bhi.y, x.y), std::max(bhi.z, x.z)};
        }
      if (!(blo.x <= bhi.x)) continue;
      swept_bounds(motions[b], blo, bhi);
      grow_to(blo);
      grow_to(bhi);
    }
  }
  const float l0 = scene.physics.l0;
  if (lo.x <= hi.x) {
    const float height = std::max(hi.z - lo.z, 4 * l0);
    return {{lo.x - 4 * l0, lo.y - 4 * l0, lo.z - 4 * l0}, {hi.x + 4 * l0, hi.y + 4 * l0, hi.z + height}};
  }
  for (const Vec3& x : particles.position) grow_to(x);
  if (!(lo.x <= hi.x)) lo = hi = Vec3{};
  const float m = 10 * l0;
  return {{lo.x - m, lo.y - m, lo.z - m}, {hi.x + m, hi.y + m, hi.z + m}};
}

}  // namespace fgn
