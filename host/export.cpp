// PLY point clouds and gauge time series of trajectories (include/fgn/export.hpp).
#include "fgn/export.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <string>
#include <vector>

#include "atomic_file.hpp"
#include "fgn/context.hpp"
#include "fgn/error.hpp"
#include "fgn/neighbor_search.hpp"

namespace fgn {
namespace {

constexpr double nan = std::numeric_limits<double>::quiet_NaN();

// Appends the bytes of a little-endian value (x86 and Arm hosts are little-endian).
template <typename T>
void put(std::string& s, T v) {
  s.append(reinterpret_cast<const char*>(&v), sizeof v);
}

bool parse_numbers(const std::string& text, std::size_t count, std::vector<double>& out) {
  out.clear();
  std::size_t pos = 0;
  while (pos <= text.size()) {
    const std::size_t comma = std::min(text.find(',', pos), text.size());
    const std::string t = text.substr(pos, comma - pos);
    char* end = nullptr;
    const double v = std::strtod(t.c_str(), &end);
    if (t.empty() || end != t.c_str() + t.size() || !std::isfinite(v)) return false;
    out.push_back(v);
    pos = comma + 1;
  }
  return out.size() == count;
}

}  // namespace

void write_ply_frame(const std::string& path, const TrajectoryFrame& f) {
  std::string s = "ply\nformat binary_little_endian 1.0\n";
  s += "comment fgn trajectory frame: step " + std::to_string(f.step) + ", time " + std::to_string(f.time) + " s\n";
  s += "element vertex " + std::to_string(f.size()) + "\n";
  for (const char* p : {"x", "y", "z", "vx", "vy", "vz", "pressure", "number_density"})
    s += std::string("property float ") + p + "\n";
  s += "property uint id\nend_header\n";
  s.reserve(s.size() + f.size() * 36);
  for (std::size_t i = 0; i < f.size(); ++i) {
    for (float v : {f.position[i].x, f.position[i].y, f.position[i].z, f.velocity[i].x, f.velocity[i].y,
                    f.velocity[i].z, f.pressure[i], f.number_density[i]})
      put(s, v);
    put(s, f.id[i]);
  }
  write_file_atomically(path, s);
}

void write_ply_boundary(const std::string& path, const HostParticles& b) {
  std::string s = "ply\nformat binary_little_endian 1.0\ncomment fgn boundary particles (kind 2 wall, 3 dummy)\n";
  std::size_t n = 0;
  for (std::size_t i = 0; i < b.size(); ++i) n += b.kind[i] != ParticleKind::fluid;
  s += "element vertex " + std::to_string(n) + "\nproperty float x\nproperty float y\nproperty float z\n";
  s += "property uchar kind\nend_header\n";
  for (std::size_t i = 0; i < b.size(); ++i) {
    if (b.kind[i] == ParticleKind::fluid) continue;
    put(s, b.position[i].x);
    put(s, b.position[i].y);
    put(s, b.position[i].z);
    put(s, static_cast<std::uint8_t>(b.kind[i] == ParticleKind::wall ? 2 : 3));
  }
  write_file_atomically(path, s);
}

Gauge parse_gauge(const std::string& spec) {
  Gauge g;
  g.name = spec;
  const std::size_t colon = spec.find(':');
  const std::string kind = spec.substr(0, colon);
  const std::string arg = colon == std::string::npos ? "" : spec.substr(colon + 1);
  std::vector<double> v;
  if (kind == "height") {
    g.kind = Gauge::Kind::height;
    FGN_EXPECTS(parse_numbers(arg, 2, v), "gauge '", spec, "': expected height:X,Y (m)");
    g.at = {static_cast<float>(v[0]), static_cast<float>(v[1]), 0.f};
  } else if (kind == "pressure") {
    g.kind = Gauge::Kind::pressure;
    FGN_EXPECTS(parse_numbers(arg, 3, v), "gauge '", spec, "': expected pressure:X,Y,Z (m)");
    g.at = {static_cast<float>(v[0]), static_cast<float>(v[1]), static_cast<float>(v[2])};
  } else if (kind == "front") {
    g.kind = Gauge::Kind::front;
    FGN_EXPECTS(arg.size() == 2 && (arg[0] == '+' || arg[0] == '-') && arg[1] >= 'x' && arg[1] <= 'z', "gauge '", spec,
                "': expected front:+x, front:-x, front:+y, front:-y, front:+z or front:-z");
    g.sign = arg[0] == '+' ? 1.f : -1.f;
    g.axis = arg[1] - 'x';
  } else {
    throw Error(detail::concat("gauge '", spec, "': unknown kind '", kind, "' (height:X,Y, pressure:X,Y,Z or front:+x)"));
  }
  return g;
}

std::vector<std::uint32_t> neighbour_counts(const std::vector<Vec3>& x, float radius) {
  if (x.empty()) return {};
  Vec3 lo = x[0], hi = x[0];
  for (const Vec3& p : x) {
    lo = {std::min(lo.x, p.x), std::min(lo.y, p.y), std::min(lo.z, p.z)};
    hi = {std::max(hi.x, p.x), std::max(hi.y, p.y), std::max(hi.z, p.z)};
  }
  Context ctx(Backend::cpu);
  CellGrid grid(MemorySpace::host, make_grid(lo, hi, radius, 4 * x.size() + 1024));
  const Span<const Vec3> pts(x.data(), x.size());
  grid.bin_async(ctx, pts, 0);
  NeighborList list(MemorySpace::host);
  find_neighbors(ctx, {pts, 0}, radius, {&grid}, list);
  std::vector<std::uint32_t> counts(x.size());
  for (std::size_t i = 0; i < x.size(); ++i) counts[i] = list.offsets()[i + 1] - list.offsets()[i];
  return counts;
}

std::vector<double> gauge_values(const std::vector<Gauge>& gauges, const TrajectoryFrame& f, double l0) {
  bool need_counts = false;
  for (const Gauge& g : gauges) need_counts = need_counts || g.kind != Gauge::Kind::pressure;
  const std::vector<std::uint32_t> counts =
      need_counts ? neighbour_counts(f.position, static_cast<float>(2.1 * l0)) : std::vector<std::uint32_t>{};
  const double re = 2.1 * l0;
  std::vector<double> out;
  for (const Gauge& g : gauges) {
    double value = nan;
    switch (g.kind) {
      case Gauge::Kind::height: {
        double top = -std::numeric_limits<double>::infinity();
        for (std::size_t i = 0; i < f.size(); ++i) {
          const double dx = f.position[i].x - g.at.x, dy = f.position[i].y - g.at.y;
          if (counts[i] >= 2 && dx * dx + dy * dy <= l0 * l0) top = std::max(top, static_cast<double>(f.position[i].z));
        }
        if (std::isfinite(top)) value = top + 0.5 * l0;
        break;
      }
      case Gauge::Kind::pressure: {
        double sw = 0, swp = 0;
        for (std::size_t i = 0; i < f.size(); ++i) {
          const Vec3 d = f.position[i] - g.at;
          const double r = std::sqrt(static_cast<double>(dot(d, d)));
          if (r >= re) continue;
          const double w = r > 0 ? re / r - 1 : 1e6;  // a particle on the probe dominates
          sw += w;
          swp += w * f.pressure[i];
        }
        if (sw > 0) value = swp / sw;
        break;
      }
      case Gauge::Kind::front: {
        double lead = -std::numeric_limits<double>::infinity();
        for (std::size_t i = 0; i < f.size(); ++i) {
          const Vec3 p = f.position[i];
          const double c = g.axis == 0 ? p.x : g.axis == 1 ? p.y : p.z;
          if (counts[i] >= 2) lead = std::max(lead, g.sign * c);
        }
        if (std::isfinite(lead)) value = g.sign * (lead + 0.5 * l0);
        break;
      }
    }
    out.push_back(value);
  }
  return out;
}

}  // namespace fgn
