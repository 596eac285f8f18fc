// Triangle meshes: OBJ, STL and PLY readers, the closedness check, placement, and the inside and
// distance queries of closed meshes (include/fgn/mesh.hpp).
#include "fgn/mesh.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>
#include <string>
#include <unordered_map>
#include <vector>

#include "fgn/error.hpp"

namespace fgn {
namespace {

using detail::concat;

[[noreturn]] void fail(const std::string& path, const std::string& what) { throw Error(concat(path, ": ", what)); }

std::string read_file(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) fail(path, "mesh file not found");
  if (std::filesystem::is_directory(path, ec)) fail(path, "is a directory, not a mesh file");
  std::ifstream in(path, std::ios::binary);
  if (!in) fail(path, "cannot open the mesh file");
  std::ostringstream s;
  s << in.rdbuf();
  if (in.bad()) fail(path, "cannot read the mesh file");
  return s.str();
}

std::string lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

// A whole token as a finite double (false when it is not one).
bool parse_double(const std::string& t, double& v) {
  if (t.empty()) return false;
  char* end = nullptr;
  v = std::strtod(t.c_str(), &end);
  return end == t.c_str() + t.size() && std::isfinite(v);
}

std::vector<std::string> split_ws(const std::string& line) {
  std::vector<std::string> out;
  std::istringstream s(line);
  std::string t;
  while (s >> t) out.push_back(t);
  return out;
}

void add_fan(TriangleMesh& m, const std::vector<std::uint32_t>& poly) {
  for (std::size_t k = 1; k + 1 < poly.size(); ++k) m.triangles.push_back({poly[0], poly[k], poly[k + 1]});
}

// --- OBJ ----------------------------------------------------------------------------------------

TriangleMesh read_obj(const std::string& path, const std::string& text) {
  TriangleMesh m;
  std::istringstream in(text);
  std::string line;
  std::size_t ln = 0;
  struct Pending {
    std::vector<long long> idx;
    std::size_t line;
  };
  std::vector<Pending> faces;
  while (std::getline(in, line)) {
    ++ln;
    if (const auto hash = line.find('#'); hash != std::string::npos) line.resize(hash);
    const std::vector<std::string> t = split_ws(line);
    if (t.empty()) continue;
    if (t[0] == "v") {
      Point3d p{};
      if (t.size() < 4 || t.size() > 5 || !parse_double(t[1], p[0]) || !parse_double(t[2], p[1]) ||
          !parse_double(t[3], p[2]))
        fail(path, concat("line ", ln, ": expected 'v x y z' with finite numbers, got '", line, "'"));
      m.vertices.push_back(p);
    } else if (t[0] == "f") {
      if (t.size() < 4) fail(path, concat("line ", ln, ": a face needs at least 3 vertices, got '", line, "'"));
      Pending f{{}, ln};
      for (std::size_t k = 1; k < t.size(); ++k) {
        const std::string v = t[k].substr(0, t[k].find('/'));
        char* end = nullptr;
        const long long i = std::strtoll(v.c_str(), &end, 10);
        if (v.empty() || end != v.c_str() + v.size() || i == 0)
          fail(path, concat("line ", ln, ": '", t[k], "' is not a vertex index (1-based or negative)"));
        // Negative indices count back from the vertices read so far.
        f.idx.push_back(i > 0 ? i - 1 : static_cast<long long>(m.vertices.size()) + i);
      }
      faces.push_back(std::move(f));
    }
  }
  for (const Pending& f : faces) {
    std::vector<std::uint32_t> poly;
    for (long long i : f.idx) {
      if (i < 0 || i >= static_cast<long long>(m.vertices.size()))
        fail(path, concat("line ", f.line, ": vertex index out of range (the file has ", m.vertices.size(), " vertices)"));
      poly.push_back(static_cast<std::uint32_t>(i));
    }
    add_fan(m, poly);
  }
  return m;
}

// --- STL ----------------------------------------------------------------------------------------

template <typename T>
T load_le(const char* p) {  // little-endian value at p (the formats' byte order; x86 and Arm are little-endian)
  T v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

TriangleMesh read_stl(const std::string& path, const std::string& data) {
  TriangleMesh m;
  if (data.size() >= 84) {
    const std::uint64_t n = load_le<std::uint32_t>(data.data() + 80);
    if (data.size() == 84 + 50 * n) {
      for (std::uint64_t t = 0; t < n; ++t) {
        const char* rec = data.data() + 84 + 50 * t + 12;  // after the facet normal
        const auto first = static_cast<std::uint32_t>(m.vertices.size());
        for (int v = 0; v < 3; ++v) {
          Point3d p{};
          for (int a = 0; a < 3; ++a) p[a] = load_le<float>(rec + 12 * v + 4 * a);
          if (!std::isfinite(p[0]) || !std::isfinite(p[1]) || !std::isfinite(p[2]))
            fail(path, concat("triangle ", t, ": non-finite vertex coordinate"));
          m.vertices.push_back(p);
        }
        m.triangles.push_back({first, first + 1, first + 2});
      }
      return m;
    }
  }
  // ASCII: solid … facet normal … outer loop vertex x y z (×3) endloop endfacet … endsolid
  std::istringstream in(data);
  std::string tok;
  if (!(in >> tok) || lower(tok) != "solid")
    fail(path, "not an STL file (neither binary with a matching triangle count nor ASCII starting with 'solid')");
  std::size_t facet = 0, in_facet = 0;
  bool open = false, ended = false;
  while (in >> tok) {
    const std::string t = lower(tok);
    if (t == "endsolid") ended = true;
    if (t == "facet") {
      if (open) fail(path, concat("facet ", facet, ": 'facet' before the previous 'endfacet'"));
      open = true;
      in_facet = 0;
    } else if (t == "vertex") {
      if (!open) fail(path, concat("facet ", facet, ": 'vertex' outside a facet"));
      Point3d p{};
      for (int a = 0; a < 3; ++a) {
        std::string c;
        if (!(in >> c) || !parse_double(c, p[a])) fail(path, concat("facet ", facet, ": malformed vertex"));
      }
      m.vertices.push_back(p);
      ++in_facet;
    } else if (t == "endfacet") {
      if (!open || in_facet != 3) fail(path, concat("facet ", facet, ": expected 3 vertices, got ", in_facet));
      const auto first = static_cast<std::uint32_t>(m.vertices.size() - 3);
      m.triangles.push_back({first, first + 1, first + 2});
      open = false;
      ++facet;
    }
  }
  if (open) fail(path, concat("facet ", facet, ": the file ends inside the facet (truncated?)"));
  if (!ended) fail(path, concat("the file ends after facet ", facet, " without 'endsolid' (truncated?)"));
  return m;
}

// --- PLY ----------------------------------------------------------------------------------------

enum class PlyType { i8, u8, i16, u16, i32, u32, f32, f64 };

bool ply_type(const std::string& name, PlyType& t) {
  static const std::pair<const char*, PlyType> names[] = {
      {"char", PlyType::i8},   {"int8", PlyType::i8},     {"uchar", PlyType::u8},   {"uint8", PlyType::u8},
      {"short", PlyType::i16}, {"int16", PlyType::i16},   {"ushort", PlyType::u16}, {"uint16", PlyType::u16},
      {"int", PlyType::i32},   {"int32", PlyType::i32},   {"uint", PlyType::u32},   {"uint32", PlyType::u32},
      {"float", PlyType::f32}, {"float32", PlyType::f32}, {"double", PlyType::f64}, {"float64", PlyType::f64}};
  for (const auto& [n, v] : names)
    if (name == n) {
      t = v;
      return true;
    }
  return false;
}

std::size_t ply_size(PlyType t) {
  switch (t) {
    case PlyType::i8: case PlyType::u8: return 1;
    case PlyType::i16: case PlyType::u16: return 2;
    case PlyType::i32: case PlyType::u32: case PlyType::f32: return 4;
    case PlyType::f64: return 8;
  }
  return 1;
}

struct PlyProperty {
  std::string name;
  PlyType type = PlyType::f32;
  bool list = false;
  PlyType count_type = PlyType::u8;
};

struct PlyElement {
  std::string name;
  std::uint64_t count = 0;
  std::vector<PlyProperty> props;
};

// Reads values of a PLY body: ASCII tokens or binary of either byte order.
class PlyReader {
 public:
  PlyReader(const std::string& path, const std::string& data, std::size_t pos, int format)
      : path_(path), data_(data), pos_(pos), format_(format) {}

  double value(PlyType t, const std::string& where) {
    if (format_ == 0) {
      while (pos_ < data_.size() && std::isspace(static_cast<unsigned char>(data_[pos_]))) ++pos_;
      const std::size_t start = pos_;
      while (pos_ < data_.size() && !std::isspace(static_cast<unsigned char>(data_[pos_]))) ++pos_;
      double v = 0;
      if (start == pos_) fail(path_, where + ": the file ends early (truncated?)");
      if (!parse_double(data_.substr(start, pos_ - start), v)) fail(path_, where + ": malformed number");
      return v;
    }
    const std::size_t n = ply_size(t);
    if (pos_ + n > data_.size()) fail(path_, where + ": the file ends early (truncated?)");
    char b[8];
    std::memcpy(b, data_.data() + pos_, n);
    pos_ += n;
    if (format_ == 2) std::reverse(b, b + n);  // big-endian file
    switch (t) {
      case PlyType::i8: return static_cast<std::int8_t>(b[0]);
      case PlyType::u8: return static_cast<std::uint8_t>(b[0]);
      case PlyType::i16: return load_le<std::int16_t>(b);
      case PlyType::u16: return load_le<std::uint16_t>(b);
      case PlyType::i32: return load_le<std::int32_t>(b);
      case PlyType::u32: return load_le<std::uint32_t>(b);
      case PlyType::f32: return load_le<float>(b);
      case PlyType::f64: return load_le<double>(b);
    }
    return 0;
  }

 private:
  const std::string& path_;
  const std::string& data_;
  std::size_t pos_;
  int format_;  // 0 ascii, 1 little-endian, 2 big-endian
};

TriangleMesh read_ply(const std::string& path, const std::string& data) {
  std::size_t pos = 0;
  std::size_t ln = 0;
  const auto next_line = [&](std::string& line) {
    if (pos >= data.size()) fail(path, "the PLY header has no 'end_header'");
    std::size_t e = data.find('\n', pos);
    if (e == std::string::npos) e = data.size();
    line = data.substr(pos, e - pos);
    if (!line.empty() && line.back() == '\r') line.pop_back();
    pos = e + 1;
    ++ln;
  };
  std::string line;
  next_line(line);
  if (line != "ply") fail(path, "not a PLY file (the first line is not 'ply')");
  int format = -1;
  std::vector<PlyElement> elements;
  for (;;) {
    next_line(line);
    const std::vector<std::string> t = split_ws(line);
    if (t.empty() || t[0] == "comment" || t[0] == "obj_info") continue;
    if (t[0] == "end_header") break;
    if (t[0] == "format") {
      if (t.size() != 3) fail(path, concat("header line ", ln, ": malformed format line"));
      if (t[1] == "ascii") format = 0;
      else if (t[1] == "binary_little_endian") format = 1;
      else if (t[1] == "binary_big_endian") format = 2;
      else fail(path, concat("header line ", ln, ": unknown format '", t[1], "'"));
    } else if (t[0] == "element") {
      double n = 0;
      if (t.size() != 3 || !parse_double(t[2], n) || n < 0 || std::floor(n) != n || n > 4e9)
        fail(path, concat("header line ", ln, ": expected 'element NAME COUNT'"));
      elements.push_back({t[1], static_cast<std::uint64_t>(n), {}});
    } else if (t[0] == "property") {
      if (elements.empty()) fail(path, concat("header line ", ln, ": a property before any element"));
      PlyProperty p;
      bool ok = false;
      if (t.size() == 5 && t[1] == "list")
        ok = ply_type(t[2], p.count_type) && ply_type(t[3], p.type) && (p.list = true, p.name = t[4], true);
      else if (t.size() == 3)
        ok = ply_type(t[1], p.type) && (p.name = t[2], true);
      if (!ok) fail(path, concat("header line ", ln, ": malformed property '", line, "'"));
      elements.back().props.push_back(p);
    } else {
      fail(path, concat("header line ", ln, ": unknown keyword '", t[0], "'"));
    }
  }
  if (format < 0) fail(path, "the PLY header has no format line");

  TriangleMesh m;
  PlyReader r(path, data, pos, format);
  bool have_vertices = false;
  for (const PlyElement& e : elements) {
    int ix = -1, iy = -1, iz = -1, iface = -1;
    for (std::size_t k = 0; k < e.props.size(); ++k) {
      const std::string& n = e.props[k].name;
      if (e.name == "vertex" && !e.props[k].list) {
        if (n == "x") ix = static_cast<int>(k);
        if (n == "y") iy = static_cast<int>(k);
        if (n == "z") iz = static_cast<int>(k);
      }
      if (e.name == "face" && e.props[k].list && (n == "vertex_indices" || n == "vertex_index")) iface = static_cast<int>(k);
    }
    if (e.name == "vertex") {
      if (ix < 0 || iy < 0 || iz < 0) fail(path, "the vertex element lacks one of the properties x, y, z");
      have_vertices = true;
    }
    if (e.name == "face" && iface < 0) fail(path, "the face element has no list property vertex_indices");
    for (std::uint64_t i = 0; i < e.count; ++i) {
      const std::string where = concat(e.name, " ", i);
      Point3d p{};
      for (std::size_t k = 0; k < e.props.size(); ++k) {
        const PlyProperty& pr = e.props[k];
        if (!pr.list) {
          const double v = r.value(pr.type, where);
          if (static_cast<int>(k) == ix) p[0] = v;
          if (static_cast<int>(k) == iy) p[1] = v;
          if (static_cast<int>(k) == iz) p[2] = v;
          continue;
        }
        const double cnt = r.value(pr.count_type, where);
        if (cnt < 0 || cnt > 1e6 || std::floor(cnt) != cnt) fail(path, where + ": malformed list length");
        std::vector<std::uint32_t> poly;
        for (int c = 0; c < static_cast<int>(cnt); ++c) {
          const double v = r.value(pr.type, where);
          if (static_cast<int>(k) != iface) continue;
          if (!have_vertices || v < 0 || std::floor(v) != v || v >= static_cast<double>(m.vertices.size()))
            fail(path, concat(where, ": vertex index ", v, " out of range (", m.vertices.size(), " vertices)"));
          poly.push_back(static_cast<std::uint32_t>(v));
        }
        if (static_cast<int>(k) == iface) {
          if (poly.size() < 3) fail(path, where + ": a face needs at least 3 vertices");
          add_fan(m, poly);
        }
      }
      if (e.name == "vertex") {
        if (!std::isfinite(p[0]) || !std::isfinite(p[1]) || !std::isfinite(p[2]))
          fail(path, where + ": non-finite coordinate");
        m.vertices.push_back(p);
      }
    }
  }
  return m;
}

// --- geometry -----------------------------------------------------------------------------------

Point3d sub(const Point3d& a, const Point3d& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
double dot(const Point3d& a, const Point3d& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
Point3d cross(const Point3d& a, const Point3d& b) {
  return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
std::string format(const Point3d& p) { return concat("(", p[0], ", ", p[1], ", ", p[2], ")"); }

// Squared distance from p to triangle abc (closest point by Voronoi regions of the triangle).
double distance2_to_triangle(const Point3d& p, const Point3d& a, const Point3d& b, const Point3d& c) {
  const Point3d ab = sub(b, a), ac = sub(c, a), ap = sub(p, a);
  const auto d2 = [&](const Point3d& q) { const Point3d d = sub(p, q); return dot(d, d); };
  const auto along = [](const Point3d& o, const Point3d& e, double t) {
    return Point3d{o[0] + t * e[0], o[1] + t * e[1], o[2] + t * e[2]};
  };
  const double d1 = dot(ab, ap), d2v = dot(ac, ap);
  if (d1 <= 0 && d2v <= 0) return d2(a);
  const Point3d bp = sub(p, b);
  const double d3 = dot(ab, bp), d4 = dot(ac, bp);
  if (d3 >= 0 && d4 <= d3) return d2(b);
  const double vc = d1 * d4 - d3 * d2v;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) return d2(along(a, ab, d1 / (d1 - d3)));
  const Point3d cp = sub(p, c);
  const double d5 = dot(ab, cp), d6 = dot(ac, cp);
  if (d6 >= 0 && d5 <= d6) return d2(c);
  const double vb = d5 * d2v - d1 * d6;
  if (vb <= 0 && d2v >= 0 && d6 <= 0) return d2(along(a, ac, d2v / (d2v - d6)));
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) return d2(along(b, sub(c, b), (d4 - d3) / ((d4 - d3) + (d5 - d6))));
  const double denom = 1.0 / (va + vb + vc);
  const double v = vb * denom, w = vc * denom;
  return d2({a[0] + ab[0] * v + ac[0] * w, a[1] + ab[1] * v + ac[1] * w, a[2] + ab[2] * v + ac[2] * w});
}

// Axis-aligned bounds.
struct Box {
  Point3d lo, hi;
  explicit Box(const Point3d& p) : lo(p), hi(p) {}
  void grow(const Point3d& p) {
    for (int a = 0; a < 3; ++a) lo[a] = std::min(lo[a], p[a]), hi[a] = std::max(hi[a], p[a]);
  }
  void grow(const Box& b) { grow(b.lo), grow(b.hi); }
};

Box triangle_box(const TriangleMesh& m, const std::array<std::uint32_t, 3>& t) {
  Box b(m.vertices[t[0]]);
  b.grow(m.vertices[t[1]]);
  b.grow(m.vertices[t[2]]);
  return b;
}

struct PointHash {
  std::size_t operator()(const Point3d& p) const {
    std::size_t h = 1469598103934665603ull;
    for (double v : p) {
      std::uint64_t bits;
      const double z = v == 0 ? 0.0 : v;  // -0 and +0 are one position
      std::memcpy(&bits, &z, sizeof bits);
      h = (h ^ bits) * 1099511628211ull;
    }
    return h;
  }
};

}  // namespace

TriangleMesh load_mesh(const std::string& path) {
  const std::string ext = lower(std::filesystem::path(path).extension().string());
  if (ext != ".obj" && ext != ".stl" && ext != ".ply")
    fail(path, "unknown mesh format '" + ext + "' (expected .obj, .stl or .ply)");
  const std::string data = read_file(path);
  TriangleMesh m = ext == ".obj" ? read_obj(path, data) : ext == ".stl" ? read_stl(path, data) : read_ply(path, data);
  if (m.triangles.empty()) fail(path, "the mesh has no triangles");
  return m;
}

void check_closed_mesh(const TriangleMesh& mesh, const std::string& what) {
  if (mesh.triangles.empty()) throw Error(what + ": the mesh has no triangles");
  // Merge vertices at equal positions (STL stores every triangle's corners separately).
  std::unordered_map<Point3d, std::uint32_t, PointHash> ids;
  std::vector<std::uint32_t> id(mesh.vertices.size());
  for (std::size_t v = 0; v < mesh.vertices.size(); ++v) {
    Point3d p = mesh.vertices[v];
    for (double& c : p) c = c == 0 ? 0.0 : c;
    id[v] = ids.emplace(p, static_cast<std::uint32_t>(ids.size())).first->second;
  }
  Box bounds(mesh.vertices[0]);
  for (const Point3d& p : mesh.vertices) bounds.grow(p);
  const double size = std::max({bounds.hi[0] - bounds.lo[0], bounds.hi[1] - bounds.lo[1], bounds.hi[2] - bounds.lo[2]});
  std::unordered_map<std::uint64_t, int> edges;
  for (std::size_t t = 0; t < mesh.triangles.size(); ++t) {
    const auto& tri = mesh.triangles[t];
    const std::uint32_t a = id[tri[0]], b = id[tri[1]], c = id[tri[2]];
    const Point3d& pa = mesh.vertices[tri[0]];
    if (a == b || b == c || a == c)
      throw Error(concat(what, ": triangle ", t, " is degenerate (two of its corners coincide at ", format(pa), ")"));
    const Point3d n = cross(sub(mesh.vertices[tri[1]], pa), sub(mesh.vertices[tri[2]], pa));
    if (!(std::sqrt(dot(n, n)) > 1e-12 * size * size))
      throw Error(concat(what, ": triangle ", t, " is degenerate (zero area, corners in a line through ", format(pa), ")"));
    for (const auto& [u, v] : {std::pair{a, b}, std::pair{b, c}, std::pair{c, a}})
      ++edges[(static_cast<std::uint64_t>(std::min(u, v)) << 32) | std::max(u, v)];
  }
  std::vector<Point3d> pos(ids.size());
  for (const auto& [p, i] : ids) pos[i] = p;
  std::size_t bad = 0;
  std::uint64_t first = 0;
  int first_count = 0;
  for (const auto& [e, count] : edges)
    if (count != 2 && (bad++ == 0 || e < first)) first = e, first_count = count;
  if (bad > 0)
    throw Error(concat(what, ": the mesh is not closed: ", bad, " edge", bad == 1 ? "" : "s",
                       " not shared by exactly two triangles (the edge ", format(pos[first >> 32]), " - ",
                       format(pos[first & 0xffffffffu]), " belongs to ", first_count, "); a volume needs a watertight surface"));
}

TriangleMesh transformed(const TriangleMesh& mesh, const MeshTransform& t) {
  constexpr double deg = 3.14159265358979323846 / 180.0;
  const double cx = std::cos(t.rotate_deg[0] * deg), sx = std::sin(t.rotate_deg[0] * deg);
  const double cy = std::cos(t.rotate_deg[1] * deg), sy = std::sin(t.rotate_deg[1] * deg);
  const double cz = std::cos(t.rotate_deg[2] * deg), sz = std::sin(t.rotate_deg[2] * deg);
  TriangleMesh out = mesh;
  for (Point3d& p : out.vertices) {
    double x = p[0] * t.scale[0], y = p[1] * t.scale[1], z = p[2] * t.scale[2];
    double y1 = cx * y - sx * z, z1 = sx * y + cx * z;  // about x
    y = y1, z = z1;
    double x1 = cy * x + sy * z;  // about y
    z1 = -sy * x + cy * z;
    x = x1, z = z1;
    x1 = cz * x - sz * y;  // about z
    y1 = sz * x + cz * y;
    p = {x1 + t.translate[0], y1 + t.translate[1], z + t.translate[2]};
  }
  // A mirroring scale (an odd number of negative factors) turns the triangles inside out; keep
  // them facing outwards.
  if (t.scale[0] * t.scale[1] * t.scale[2] < 0)
    for (auto& tri : out.triangles) std::swap(tri[1], tri[2]);
  return out;
}

MeshVolume::MeshVolume(TriangleMesh mesh, double max_distance) : mesh_(std::move(mesh)), max_distance_(max_distance) {
  FGN_EXPECTS(!mesh_.triangles.empty(), "MeshVolume: the mesh has no triangles");
  FGN_EXPECTS(max_distance > 0 && std::isfinite(max_distance), "MeshVolume: max_distance must be positive");
  std::vector<Box> boxes;  // of the triangles
  boxes.reserve(mesh_.triangles.size());
  for (const auto& tri : mesh_.triangles) boxes.push_back(triangle_box(mesh_, tri));
  Box bounds = boxes[0];
  for (const Box& b : boxes) bounds.grow(b);
  lo_ = bounds.lo;
  hi_ = bounds.hi;
  const double size = std::max({hi_[0] - lo_[0], hi_[1] - lo_[1], hi_[2] - lo_[2], 1e-30});
  FGN_EXPECTS(std::isfinite(size) && size < 1e12, "the mesh's extent (", size, " m) is not a scene's size");
  ray_dy_ = 1e-7 * size;
  ray_dz_ = 0.7548776662466927e-7 * size;

  // (y, z) bins for the crossing queries, about two triangles' extents per bin.
  const auto n = static_cast<double>(mesh_.triangles.size());
  ny_ = nz_ = static_cast<int>(std::clamp(std::ceil(std::sqrt(n / 2.0)), 1.0, 1024.0));
  cy_ = std::max(hi_[1] - lo_[1], 1e-30) / ny_;
  cz_ = std::max(hi_[2] - lo_[2], 1e-30) / nz_;
  yz_bins_.resize(static_cast<std::size_t>(ny_) * nz_);
  const auto bin = [](double v, double lo, double c, int count) {
    return std::clamp(static_cast<int>(std::floor((v - lo) / c)), 0, count - 1);
  };
  // Cubes of at least max_distance (so that a query needs only the 27 cells around it) for the
  // distance queries, from lo − cell; at most about 512 along the largest extent.
  cell_ = std::max(max_distance_, size / 512);
  for (int a = 0; a < 3; ++a)
    dims_[a] = static_cast<std::int64_t>(std::floor((hi_[a] - lo_[a] + 2 * cell_) / cell_)) + 1;
  const auto cell_of = [&](double v, int a) {
    return static_cast<std::int64_t>(std::floor((v - lo_[a] + cell_) / cell_));
  };
  double entries = 0;
  for (const Box& b : boxes) {
    double cells = 1;
    for (int a = 0; a < 3; ++a) cells *= static_cast<double>(cell_of(b.hi[a], a) - cell_of(b.lo[a], a) + 1);
    entries += cells;
  }
  FGN_EXPECTS(entries < 134217728.0, "the mesh's ", mesh_.triangles.size(), " triangles would fill ", entries,
              " cells of the distance grid (more than 2^27); is the mesh's scale right?");
  for (std::uint32_t t = 0; t < mesh_.triangles.size(); ++t) {
    const Point3d &tlo = boxes[t].lo, &thi = boxes[t].hi;
    for (int j = bin(tlo[1], lo_[1], cy_, ny_); j <= bin(thi[1], lo_[1], cy_, ny_); ++j)
      for (int k = bin(tlo[2], lo_[2], cz_, nz_); k <= bin(thi[2], lo_[2], cz_, nz_); ++k)
        yz_bins_[static_cast<std::size_t>(j) * nz_ + k].push_back(t);
    std::int64_t c0[3], c1[3];
    for (int a = 0; a < 3; ++a) c0[a] = cell_of(tlo[a], a), c1[a] = cell_of(thi[a], a);
    for (std::int64_t i = c0[0]; i <= c1[0]; ++i)
      for (std::int64_t j = c0[1]; j <= c1[1]; ++j)
        for (std::int64_t k = c0[2]; k <= c1[2]; ++k) cells_[cell_key(i, j, k)].push_back(t);
  }
}

std::int64_t MeshVolume::cell_key(std::int64_t i, std::int64_t j, std::int64_t k) const {
  return (i * dims_[1] + j) * dims_[2] + k;
}

std::vector<double> MeshVolume::crossings(double y, double z) const {
  std::vector<double> xs;
  y += ray_dy_;
  z += ray_dz_;
  if (y < lo_[1] || y > hi_[1] || z < lo_[2] || z > hi_[2]) return xs;
  const int j = std::clamp(static_cast<int>(std::floor((y - lo_[1]) / cy_)), 0, ny_ - 1);
  const int k = std::clamp(static_cast<int>(std::floor((z - lo_[2]) / cz_)), 0, nz_ - 1);
  for (std::uint32_t t : yz_bins_[static_cast<std::size_t>(j) * nz_ + k]) {
    const Point3d& a = mesh_.vertices[mesh_.triangles[t][0]];
    const Point3d& b = mesh_.vertices[mesh_.triangles[t][1]];
    const Point3d& c = mesh_.vertices[mesh_.triangles[t][2]];
    // Barycentric weights of (y, z) in the triangle's projection on the (y, z) plane.
    const double wa = (b[1] - y) * (c[2] - z) - (c[1] - y) * (b[2] - z);
    const double wb = (c[1] - y) * (a[2] - z) - (a[1] - y) * (c[2] - z);
    const double wc = (a[1] - y) * (b[2] - z) - (b[1] - y) * (a[2] - z);
    const double sum = wa + wb + wc;
    if (sum == 0) continue;  // the triangle is edge-on to the ray
    if ((wa >= 0 && wb >= 0 && wc >= 0) || (wa <= 0 && wb <= 0 && wc <= 0))
      xs.push_back((wa * a[0] + wb * b[0] + wc * c[0]) / sum);
  }
  std::sort(xs.begin(), xs.end());
  return xs;
}

bool MeshVolume::contains(const Point3d& p) const {
  const std::vector<double> xs = crossings(p[1], p[2]);
  const auto beyond = xs.end() - std::upper_bound(xs.begin(), xs.end(), p[0]);
  return beyond % 2 == 1;
}

double MeshVolume::distance(const Point3d& p) const {
  std::int64_t c[3];
  for (int a = 0; a < 3; ++a) {
    const double f = std::floor((p[a] - lo_[a] + cell_) / cell_);
    if (!(f >= -1 && f <= static_cast<double>(dims_[a]))) return std::numeric_limits<double>::infinity();
    c[a] = static_cast<std::int64_t>(f);
  }
  double best = max_distance_ * max_distance_;
  bool found = false;
  for (std::int64_t i = std::max<std::int64_t>(c[0] - 1, 0); i <= std::min(c[0] + 1, dims_[0] - 1); ++i)
    for (std::int64_t j = std::max<std::int64_t>(c[1] - 1, 0); j <= std::min(c[1] + 1, dims_[1] - 1); ++j)
      for (std::int64_t k = std::max<std::int64_t>(c[2] - 1, 0); k <= std::min(c[2] + 1, dims_[2] - 1); ++k) {
        const auto it = cells_.find(cell_key(i, j, k));
        if (it == cells_.end()) continue;
        for (std::uint32_t t : it->second) {
          const auto& tri = mesh_.triangles[t];
          const double d2 = distance2_to_triangle(p, mesh_.vertices[tri[0]], mesh_.vertices[tri[1]], mesh_.vertices[tri[2]]);
          if (d2 <= best) best = d2, found = true;
        }
      }
  return found ? std::sqrt(best) : std::numeric_limits<double>::infinity();
}

}  // namespace fgn
