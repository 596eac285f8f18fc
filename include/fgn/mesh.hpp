// Triangle meshes for scene geometry: reading OBJ, STL (ASCII and binary) and PLY (ASCII and
// binary), the check that a mesh is closed, placement (scale, rotation, translation), and the inside
// and distance queries that turn a closed mesh into lattice particles (host/scene_builder.cpp).
// Coordinates are double precision throughout, so lattice points are classified the same way on
// every machine.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <unordered_map>
#include <vector>

namespace fgn {

using Point3d = std::array<double, 3>;

struct TriangleMesh {
  std::vector<Point3d> vertices;
  std::vector<std::array<std::uint32_t, 3>> triangles;  // vertex indices
};

// Reads a mesh by the file's extension (.obj, .stl or .ply, in any case). Polygons are split into
// triangle fans. OBJ: `v` and `f` lines (indices 1-based or negative, `i/t/n` forms); other lines are
// ignored. STL: binary when the size matches the triangle count in its header, else ASCII. PLY:
// ascii, binary_little_endian or binary_big_endian, vertex properties x, y, z and a face list named
// vertex_indices or vertex_index; other elements and properties are skipped. Throws fgn::Error naming
// the file (and the line or element) for a missing, unreadable or malformed file, an index out of
// range, a non-finite coordinate, or a mesh without triangles.
TriangleMesh load_mesh(const std::string& path);

// Throws fgn::Error, prefixed with `what`, unless the mesh is closed: no triangle of zero area (or
// with a repeated vertex), and, with vertices at equal positions merged, every edge shared by exactly
// two triangles. The message names the first offending triangle or edge.
void check_closed_mesh(const TriangleMesh& mesh, const std::string& what);

// Placement of a mesh in the scene: scale (per axis), then rotation about x, then y, then z (degrees,
// right-handed), then translation.
struct MeshTransform {
  Point3d scale{1, 1, 1};
  Point3d rotate_deg{0, 0, 0};
  Point3d translate{0, 0, 0};
};
TriangleMesh transformed(const TriangleMesh& mesh, const MeshTransform& t);

// Inside and distance queries on a closed mesh.
//  - Inside: the parity of the surface crossings of a ray along +x. Rays start from the query's y and
//    z moved by a fixed 1e-7 of the mesh's size, so that no ray of a lattice runs exactly through an
//    edge or vertex of a mesh whose corners lie on (half-)lattice positions.
//  - Distance: the exact distance to the nearest triangle for points within `max_distance` of the
//    surface; triangles are binned in cubes of at least that size (larger for a mesh more than 512
//    such cubes across), so a query looks at 27 cells. A mesh that would need more than 2^27 cell
//    entries (a wrong scale) is refused with fgn::Error.
class MeshVolume {
 public:
  MeshVolume(TriangleMesh mesh, double max_distance);

  const Point3d& lower() const { return lo_; }
  const Point3d& upper() const { return hi_; }

  // Sorted x positions where the line parallel to x through (y, z) crosses the surface.
  std::vector<double> crossings(double y, double z) const;
  bool contains(const Point3d& p) const;
  // Distance from p to the surface, or +infinity when it is farther than max_distance.
  double distance(const Point3d& p) const;

 private:
  std::int64_t cell_key(std::int64_t i, std::int64_t j, std::int64_t k) const;

  TriangleMesh mesh_;
  Point3d lo_{}, hi_{};
  double ray_dy_ = 0, ray_dz_ = 0;
  // Crossing queries: triangles binned by their extent in (y, z).
  int ny_ = 1, nz_ = 1;
  double cy_ = 1, cz_ = 1;
  std::vector<std::vector<std::uint32_t>> yz_bins_;
  // Distance queries: triangles binned in cubes of cell_ ≥ max_distance_.
  double max_distance_ = 0, cell_ = 0;
  std::int64_t dims_[3] = {1, 1, 1};
  std::unordered_map<std::int64_t, std::vector<std::uint32_t>> cells_;
};

}  // namespace fgn
