// Meshes: the OBJ, STL and PLY readers agree on one solid, bad files are refused with the file and
// the place, the binned inside and distance queries match brute force over every triangle, and mesh
// shapes in scenes give the particles of the equivalent built-in shapes.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <random>
#include <string>
#include <vector>

#include "fgn/error.hpp"
#include "fgn/mesh.hpp"
#include "fgn/scene.hpp"
#include "test_fgn_util.hpp"
#include "test_util.hpp"

namespace fgn {
namespace {

// The cube [lo, hi]³ as 8 corners and 6 outward quads (OBJ order, 0-based).
struct Cube {
  std::vector<Point3d> v;
  std::vector<std::array<int, 4>> quads{{0, 3, 2, 1}, {4, 5, 6, 7}, {0, 1, 5, 4}, {2, 3, 7, 6}, {1, 2, 6, 5}, {0, 4, 7, 3}};
  Cube(double lo, double hi) {
    for (int z = 0; z < 2; ++z)
      v.insert(v.end(), {{lo, lo, z ? hi : lo}, {hi, lo, z ? hi : lo}, {hi, hi, z ? hi : lo}, {lo, hi, z ? hi : lo}});
  }
  std::vector<std::array<int, 3>> triangles() const {
    std::vector<std::array<int, 3>> t;
    for (const auto& q : quads) t.push_back({q[0], q[1], q[2]}), t.push_back({q[0], q[2], q[3]});
    return t;
  }
};

void write(const std::string& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary);
  out << text;
}

std::string cube_obj(const Cube& c, bool drop_last_face = false) {
  std::string s = "# cube\no cube\n";
  for (const auto& p : c.v) s += detail::concat("v ", p[0], " ", p[1], " ", p[2], "\n");
  s += "vn 0 0 1\n";
  for (std::size_t f = 0; f + (drop_last_face ? 1 : 0) < c.quads.size(); ++f) {
    const auto& q = c.quads[f];
    // Negative (relative) indices and the v//n form on alternate faces.
    if (f % 2) s += detail::concat("f ", q[0] - 8, " ", q[1] - 8, " ", q[2] - 8, " ", q[3] - 8, "\n");
    else s += detail::concat("f ", q[0] + 1, "//1 ", q[1] + 1, "//1 ", q[2] + 1, "//1 ", q[3] + 1, "//1\n");
  }
  return s;
}

std::string cube_stl_ascii(const Cube& c) {
  std::string s = "solid cube\n";
  for (const auto& t : c.triangles()) {
    s += " facet normal 0 0 0\n  outer loop\n";
    for (int k : t) s += detail::concat("   vertex ", c.v[k][0], " ", c.v[k][1], " ", c.v[k][2], "\n");
    s += "  endloop\n endfacet\n";
  }
  return s + "endsolid cube\n";
}

std::string cube_stl_binary(const Cube& c) {
  std::string s(80, ' ');
  s.replace(0, 5, "solid");  // a binary file may start like an ASCII one; its size decides
  const auto tris = c.triangles();
  const auto n = static_cast<std::uint32_t>(tris.size());
  s.append(reinterpret_cast<const char*>(&n), 4);
  for (const auto& t : tris) {
    s.append(12, '\0');
    for (int k : t)
      for (double x : c.v[k]) {
        const float f = static_cast<float>(x);
        s.append(reinterpret_cast<const char*>(&f), 4);
      }
    s.append(2, '\0');
  }
  return s;
}

std::string cube_ply(const Cube& c, bool binary) {
  std::string s = detail::concat("ply\nformat ", binary ? "binary_little_endian" : "ascii",
                                 " 1.0\ncomment cube\nelement vertex 8\nproperty float x\nproperty float y\n",
                                 "property float z\nproperty uchar red\nelement face 6\n",
                                 "property list uchar int vertex_indices\nend_header\n");
  for (const auto& p : c.v) {
    if (binary) {
      for (double x : p) {
        const float f = static_cast<float>(x);
        s.append(reinterpret_cast<const char*>(&f), 4);
      }
      s.push_back(static_cast<char>(200));
    } else {
      s += detail::concat(p[0], " ", p[1], " ", p[2], " 200\n");
    }
  }
  for (const auto& q : c.quads) {
    if (binary) {
      s.push_back(4);
      for (int k : q) s.append(reinterpret_cast<const char*>(&k), 4);
    } else {
      s += detail::concat("4 ", q[0], " ", q[1], " ", q[2], " ", q[3], "\n");
    }
  }
  return s;
}

// Volume enclosed by a closed, outward-oriented mesh (divergence theorem).
double enclosed_volume(const TriangleMesh& m) {
  double v = 0;
  for (const auto& t : m.triangles) {
    const Point3d &a = m.vertices[t[0]], &b = m.vertices[t[1]], &c = m.vertices[t[2]];
    v += (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0]) + a[2] * (b[0] * c[1] - b[1] * c[0])) / 6;
  }
  return v;
}

std::string expect_error(const std::string& path) {
  try {
    (void)load_mesh(path);
  } catch (const Error& e) {
    return e.what();
  }
  ADD_FAILURE() << path << " was accepted";
  return {};
}

TEST(Mesh, ReadersAgreeOnOneCube) {
  const Cube c(0.025, 0.525);
  const std::string dir = test::temp_path("mesh_cube");
  write(dir + ".obj", cube_obj(c));
  write(dir + ".STL", cube_stl_ascii(c));
  write(dir + "_bin.stl", cube_stl_binary(c));
  write(dir + ".ply", cube_ply(c, false));
  write(dir + "_bin.ply", cube_ply(c, true));
  for (const char* suffix : {".obj", ".STL", "_bin.stl", ".ply", "_bin.ply"}) {
    SCOPED_TRACE(suffix);
    const TriangleMesh m = load_mesh(dir + suffix);
    EXPECT_EQ(m.triangles.size(), 12u);
    EXPECT_NO_THROW(check_closed_mesh(m, suffix));
    EXPECT_NEAR(enclosed_volume(m), 0.125, 1e-6);
  }
}

TEST(Mesh, BadFilesAreRefusedWithTheFileAndPlace) {
  const Cube c(0, 1);
  const std::string base = test::temp_path("mesh_bad");
  EXPECT_NE(expect_error(base + "_missing.obj").find("mesh file not found"), std::string::npos);
  write(base + ".off", "OFF\n");
  EXPECT_NE(expect_error(base + ".off").find("unknown mesh format '.off'"), std::string::npos);
  write(base + "_v.obj", "v 0 0 0\nv 1 x 0\n");
  const std::string v = expect_error(base + "_v.obj");
  EXPECT_NE(v.find(base + "_v.obj: line 2"), std::string::npos) << v;
  write(base + "_idx.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n");
  EXPECT_NE(expect_error(base + "_idx.obj").find("line 4: vertex index out of range"), std::string::npos);
  write(base + "_empty.obj", "v 0 0 0\n");
  EXPECT_NE(expect_error(base + "_empty.obj").find("no triangles"), std::string::npos);
  write(base + "_nan.obj", "v nan 0 0\n");
  EXPECT_NE(expect_error(base + "_nan.obj").find("line 1"), std::string::npos);
  std::string ply = cube_ply(c, true);
  write(base + "_cut.ply", ply.substr(0, ply.size() - 7));
  EXPECT_NE(expect_error(base + "_cut.ply").find("face 5: the file ends early"), std::string::npos);
  write(base + "_hdr.ply", "ply\nformat ascii 1.0\nelement vertex 1\n");
  EXPECT_NE(expect_error(base + "_hdr.ply").find("no 'end_header'"), std::string::npos);
  write(base + "_junk.stl", "not a mesh at all");
  EXPECT_NE(expect_error(base + "_junk.stl").find("not an STL file"), std::string::npos);
  std::string stl = cube_stl_ascii(c);
  write(base + "_cut.stl", stl.substr(0, stl.size() / 2));
  EXPECT_NE(expect_error(base + "_cut.stl").find("truncated"), std::string::npos);

  // Readable but not a volume: an open box, a degenerate triangle.
  write(base + "_open.obj", cube_obj(c, true));
  try {
    check_closed_mesh(load_mesh(base + "_open.obj"), "open.obj");
    ADD_FAILURE() << "an open box passed";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("open.obj: the mesh is not closed: 4 edges"), std::string::npos) << e.what();
  }
  TriangleMesh flat;
  flat.vertices = {{0, 0, 0}, {1, 0, 0}, {2, 0, 0}};
  flat.triangles = {{0, 1, 2}};
  EXPECT_THROW(check_closed_mesh(flat, "flat"), Error);
}

// Reference inside test: the generalised winding number, a sum of solid angles over every triangle.
bool inside_by_winding(const TriangleMesh& m, const Point3d& p) {
  double w = 0;
  for (const auto& t : m.triangles) {
    Point3d a, b, c;
    for (int k = 0; k < 3; ++k) {
      a[k] = m.vertices[t[0]][k] - p[k];
      b[k] = m.vertices[t[1]][k] - p[k];
      c[k] = m.vertices[t[2]][k] - p[k];
    }
    const auto len = [](const Point3d& v) { return std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]); };
    const auto dot = [](const Point3d& u, const Point3d& v) { return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]; };
    const double det = a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0]) + a[2] * (b[0] * c[1] - b[1] * c[0]);
    const double la = len(a), lb = len(b), lc = len(c);
    w += 2 * std::atan2(det, la * lb * lc + dot(a, b) * lc + dot(b, c) * la + dot(c, a) * lb);
  }
  return std::fabs(w / (4 * 3.14159265358979323846)) > 0.5;
}

// Reference distance: the smallest over every triangle, each by a fine barycentric sampling refined
// towards its best sample (independent of the closest-point construction under test).
double distance_brute(const TriangleMesh& m, const Point3d& p) {
  double best = 1e300;
  for (const auto& t : m.triangles) {
    const Point3d &a = m.vertices[t[0]], &b = m.vertices[t[1]], &c = m.vertices[t[2]];
    double box2 = 0;  // squared distance to the triangle's bounding box: a lower bound
    for (int k = 0; k < 3; ++k) {
      const double e = std::max({std::min({a[k], b[k], c[k]}) - p[k], p[k] - std::max({a[k], b[k], c[k]}), 0.0});
      box2 += e * e;
    }
    if (box2 > best) continue;
    const auto at = [&](double u, double v) {
      double d2 = 0;
      for (int k = 0; k < 3; ++k) {
        const double x = a[k] + u * (b[k] - a[k]) + v * (c[k] - a[k]) - p[k];
        d2 += x * x;
      }
      return d2;
    };
    double bu = 0, bv = 0, bd = at(0, 0);
    for (double step = 0.05; step > 1e-7; step *= 0.5) {
      const double cu = bu, cv = bv;
      for (int i = -20; i <= 20; ++i)
        for (int j = -20; j <= 20; ++j) {
          const double u = cu + i * step, v = cv + j * step;
          if (u < 0 || v < 0 || u + v > 1) continue;
          const double d = at(u, v);
          if (d < bd) bd = d, bu = u, bv = v;
        }
    }
    best = std::min(best, bd);
  }
  return std::sqrt(best);
}

TEST(Mesh, ShippedMeshesAreClosedSolids) {
  for (const char* f : {"scenes/meshes/bunny.obj", "scenes/meshes/terrain.obj"}) {
    const TriangleMesh m = load_mesh(test::source_path(f));
    EXPECT_NO_THROW(check_closed_mesh(m, f));
    EXPECT_GT(enclosed_volume(m), 0.0) << f << ": the triangles face inwards";
  }
}

TEST(Mesh, BinnedQueriesMatchBruteForceOnTheBunny) {
  const TriangleMesh bunny = load_mesh(test::source_path("scenes/meshes/bunny.obj"));
  ASSERT_NO_THROW(check_closed_mesh(bunny, "bunny"));
  MeshTransform t;
  t.scale = {0.4, 0.4, 0.4};
  t.rotate_deg = {0, 0, 30};
  t.translate = {0.3, 0.2, 0.01};
  const TriangleMesh m = transformed(bunny, t);
  EXPECT_NEAR(enclosed_volume(m), 0.064 * enclosed_volume(bunny), 1e-9);
  const double reach = 0.04;
  const MeshVolume v(m, reach);
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(0, 1);
  int inside = 0, near = 0;
  for (int s = 0; s < 400; ++s) {
    Point3d p;
    for (int a = 0; a < 3; ++a) p[a] = v.lower()[a] - 0.05 + u(rng) * (v.upper()[a] - v.lower()[a] + 0.1);
    const bool in = v.contains(p);
    EXPECT_EQ(in, inside_by_winding(m, p)) << "(" << p[0] << ", " << p[1] << ", " << p[2] << ")";
    inside += in;
    if (s % 4 == 0) {  // the distance reference is slow
      const double ref = distance_brute(m, p);
      const double d = v.distance(p);
      if (ref < reach * 0.999) {
        EXPECT_NEAR(d, ref, 1e-6);
        ++near;
      } else if (ref > reach * 1.001) {
        EXPECT_TRUE(std::isinf(d)) << d << " vs " << ref;
      }
    }
  }
  EXPECT_GT(inside, 40);  // the sample reaches both sides
  EXPECT_GT(near, 10);
}

// A scene with one obstacle (and a fluid block) whose shape is given as JSON.
Scene scene_with(const std::string& obstacle, const std::string& fluid) {
  const std::string text = R"({"physics": {"l0": 0.05}, "obstacles": [)" + obstacle + R"(], "fluid": [)" + fluid + "]}";
  return parse_scene(text, test::temp_path("mesh_scene.json"));
}

void expect_same_particles(const HostParticles& a, const HostParticles& b) {
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t p = 0; p < a.size(); ++p) {
    ASSERT_EQ(a.kind[p], b.kind[p]) << p;
    ASSERT_EQ(a.position[p], b.position[p]) << p;
  }
}

TEST(Mesh, CubeMeshesGiveTheBuiltInBoxParticles) {
  write(test::temp_path("mesh_cube_scene.obj"), cube_obj(Cube(0.025, 0.525)));
  const std::string box = R"({"shape": "box", "min": [0.025, 0.025, 0.025], "max": [0.525, 0.525, 0.525]})";
  const std::string mesh = R"({"shape": "mesh", "mesh": "mesh_cube_scene.obj"})";
  const std::string fluid_box = R"({"min": [0.725, 0.025, 0.025], "max": [0.975, 0.275, 0.275]})";
  // The same cube moved by translate and scale, as a fluid block.
  const std::string fluid_mesh =
      R"({"shape": "mesh", "mesh": "mesh_cube_scene.obj", "scale": [0.5, 0.5, 0.5], "translate": [0.7125, 0.0125, 0.0125]})";
  expect_same_particles(build_particles(scene_with(box, fluid_box)), build_particles(scene_with(mesh, fluid_mesh)));
}

TEST(Mesh, VesselLayersByDistanceOutsideTheSurface) {
  write(test::temp_path("mesh_vessel.obj"), cube_obj(Cube(0.025, 0.525)));
  const Scene s = scene_with(R"({"shape": "mesh", "mesh": "mesh_vessel.obj", "side": "outside"})",
                             R"({"min": [0.025, 0.025, 0.025], "max": [0.525, 0.525, 0.275]})");
  const HostParticles p = build_particles(s);
  std::size_t fluid = 0, walls = 0;
  for (std::size_t i = 0; i < p.size(); ++i) {
    const Vec3 x = p.position[i];
    if (p.kind[i] == ParticleKind::fluid) {
      ++fluid;
      continue;
    }
    // Distance from x to the cube [0.025, 0.525]³ from outside.
    double d2 = 0;
    for (float c : {x.x, x.y, x.z}) {
      const double e = std::max({0.025 - c, c - 0.525, 0.0});
      d2 += e * e;
    }
    const double d = std::sqrt(d2);
    ASSERT_GT(d, 0.0) << "a boundary particle inside the vessel";
    ASSERT_LT(d, 4 * 0.05);
    EXPECT_EQ(p.kind[i] == ParticleKind::wall, d < 2 * 0.05) << d;
    walls += p.kind[i] == ParticleKind::wall;
  }
  EXPECT_EQ(fluid, 10u * 10u * 5u);
  // Within 2 l0 of the cube: 2 layers on the 6 faces (1200), 3 offsets along the 12 edges (360) and 4 at
  // the 8 corners (32); the Chebyshev shells of a box container would hold 1616.
  EXPECT_EQ(walls, 1200u + 360u + 32u);
}

TEST(Mesh, BunnyFluidFillsItsVolume) {
  const Scene s = parse_scene(R"({"physics": {"l0": 0.02}, "fluid": [{"shape": "mesh", "mesh": ")" +
                                  test::source_path("scenes/meshes/bunny.obj") + R"(", "scale": 0.5}]})",
                              "bunny_fluid.json");
  const HostParticles p = build_particles(s);
  const double volume = 0.125 * enclosed_volume(load_mesh(test::source_path("scenes/meshes/bunny.obj")));
  EXPECT_NEAR(static_cast<double>(p.size()) * 0.02 * 0.02 * 0.02, volume, 0.05 * volume);
}

TEST(Mesh, SceneErrorsNameTheKey) {
  const auto error_of = [](const std::string& obstacle) {
    try {
      (void)build_particles(scene_with(obstacle, R"({"min": [2, 2, 2], "max": [2.2, 2.2, 2.2]})"));
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  EXPECT_NE(error_of(R"({"shape": "mesh", "mesh": "no_such.obj"})").find("obstacles[0].mesh: no such mesh file"),
            std::string::npos);
  write(test::temp_path("mesh_open.obj"), cube_obj(Cube(0, 1), true));
  const std::string open = error_of(R"({"shape": "mesh", "mesh": "mesh_open.obj"})");
  EXPECT_NE(open.find("obstacles[0].mesh: "), std::string::npos) << open;
  EXPECT_NE(open.find("not closed"), std::string::npos) << open;
  write(test::temp_path("mesh_ok.obj"), cube_obj(Cube(0, 1)));
  EXPECT_NE(error_of(R"({"shape": "mesh", "mesh": "mesh_ok.obj", "scale": -1})").find("obstacles[0].scale: must be positive"),
            std::string::npos);
  EXPECT_NE(error_of(R"({"shape": "mesh", "mesh": "mesh_ok.obj", "side": "left"})").find("obstacles[0].side"),
            std::string::npos);
  EXPECT_NE(error_of(R"({"shape": "mesh", "mesh": "mesh_ok.obj", "radius": 1})").find("obstacles[0].radius: unknown key"),
            std::string::npos);
}

}  // namespace
}  // namespace fgn
