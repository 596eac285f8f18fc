#include "fgn/render.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numeric>

#include "fgn/error.hpp"

namespace fgn {

namespace {

struct V3 {
  double x, y, z;
};
V3 v3(Vec3 a) { return {a.x, a.y, a.z}; }
V3 sub(V3 a, V3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
double dotd(V3 a, V3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
V3 cross(V3 a, V3 b) { return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x}; }
V3 unit(V3 a) {
  const double n = std::sqrt(dotd(a, a));
  return n > 0 ? V3{a.x / n, a.y / n, a.z / n} : V3{0, 0, 0};
}

// Perspective projection of the camera.
struct View {
  V3 eye, f, r, u;
  double focal, cx, cy;
  View(const Camera& c, int w, int h) {
    eye = v3(c.eye);
    f = unit(sub(v3(c.target), eye));
    r = unit(cross(f, v3(c.up)));
    if (dotd(r, r) == 0) r = unit(cross(f, V3{0, 1, 0}));
    u = cross(r, f);
    focal = 0.5 * h / std::tan(0.5 * c.fov_deg * 3.14159265358979 / 180.0);
    cx = 0.5 * w;
    cy = 0.5 * h;
  }
  // Screen position and depth; depth <= 0 is behind the camera.
  bool project(Vec3 p, double& sx, double& sy, double& depth) const {
    const V3 d = sub(v3(p), eye);
    depth = dotd(d, f);
    if (depth <= 1e-6) return false;
    sx = cx + dotd(d, r) / depth * focal;
    sy = cy - dotd(d, u) / depth * focal;
    return true;
  }
};

struct Sprite {
  double depth, sx, sy, radius;
  Rgba colour;
  bool sphere;
};

Rgba lerp(Rgba a, Rgba b, double t) {
  auto c = [t](std::uint8_t x, std::uint8_t y) { return static_cast<std::uint8_t>(std::lround(x + (y - x) * t)); };
  return {c(a.r, b.r), c(a.g, b.g), c(a.b, b.b), 255};
}

// A lit sphere: Lambert shading from a light above-left of the viewer, a small highlight, and an
// anti-aliased rim.
void draw_sphere(Image& img, const Sprite& s) {
  const double r = s.radius;
  const int x0 = static_cast<int>(std::floor(s.sx - r)), x1 = static_cast<int>(std::ceil(s.sx + r));
  const int y0 = static_cast<int>(std::floor(s.sy - r)), y1 = static_cast<int>(std::ceil(s.sy + r));
  const V3 light = unit(V3{-0.45, 0.6, 0.75});
  for (int y = y0; y <= y1; ++y)
    for (int x = x0; x <= x1; ++x) {
      const double dx = (x + 0.5 - s.sx) / r, dy = (y + 0.5 - s.sy) / r;
      const double d2 = dx * dx + dy * dy;
      const double edge = (1.0 - std::sqrt(d2)) * r;  // pixels inside the rim
      if (edge <= -0.5) continue;
      const double coverage = std::clamp(edge + 0.5, 0.0, 1.0);
      const double nz = std::sqrt(std::max(0.0, 1.0 - d2));
      const V3 n{dx, -dy, nz};
      const double diffuse = std::max(0.0, dotd(n, light));
      const double shade = 0.35 + 0.65 * diffuse;
      const double spec = std::pow(std::max(0.0, 2 * diffuse * n.z - light.z), 24) * 0.35;
      auto ch = [&](std::uint8_t v) {
        return static_cast<std::uint8_t>(std::clamp(v * shade + 255.0 * spec, 0.0, 255.0));
      };
      img.blend_pixel(x, y, Rgba{ch(s.colour.r), ch(s.colour.g), ch(s.colour.b), s.colour.a}, coverage);
    }
}

double percentile(std::vector<float> v, double q) {
  v.erase(std::remove_if(v.begin(), v.end(), [](float x) { return !std::isfinite(x); }), v.end());
  if (v.empty()) return 0.0;
  const std::size_t k = static_cast<std::size_t>(q * static_cast<double>(v.size() - 1));
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(k), v.end());
  return v[k];
}

}  // namespace

const char* to_string(ColourField f) {
  switch (f) {
    case ColourField::speed: return "speed";
    case ColourField::pressure: return "pressure";
    case ColourField::density: return "density";
  }
  return "?";
}

ColourField parse_colour_field(const std::string& name) {
  if (name == "speed") return ColourField::speed;
  if (name == "pressure") return ColourField::pressure;
  if (name == "density") return ColourField::density;
  throw Error(detail::concat("unknown colour field '", name, "' (expected speed, pressure or density)"));
}

Camera default_camera(const Aabb& box, double aspect, double fov_deg) {
  const V3 lo = v3(box.min), hi = v3(box.max);
  const V3 c{0.5 * (lo.x + hi.x), 0.5 * (lo.y + hi.y), 0.5 * (lo.z + hi.z)};
  const double diag = std::sqrt(dotd(sub(hi, lo), sub(hi, lo)));
  const V3 dir = unit(V3{0.55, -1.0, 0.6});
  const double half = 0.5 * fov_deg * 3.14159265358979 / 180.0;
  const double fit = std::tan(half) * std::min(1.0, aspect);
  const double dist = 0.55 * diag / fit;
  Camera cam;
  cam.target = {static_cast<float>(c.x), static_cast<float>(c.y), static_cast<float>(c.z)};
  cam.eye = {static_cast<float>(c.x + dir.x * dist), static_cast<float>(c.y + dir.y * dist),
             static_cast<float>(c.z + dir.z * dist)};
  cam.fov_deg = fov_deg;
  return cam;
}

Rgba field_colour(double t) {
  static const Rgba stops[] = {{13, 42, 120, 255}, {40, 110, 200, 255}, {120, 190, 235, 255}, {245, 245, 240, 255},
                               {250, 170, 60, 255}, {205, 60, 30, 255}};
  constexpr int n = sizeof stops / sizeof stops[0];
  if (!std::isfinite(t)) t = 0;
  t = std::clamp(t, 0.0, 1.0) * (n - 1);
  const int k = std::min(n - 2, static_cast<int>(t));
  return lerp(stops[k], stops[k + 1], t - k);
}

Image render_particles(const std::vector<Vec3>& fluid, const std::vector<float>& values, const HostParticles& walls,
                       float l0, const RenderOptions& o) {
  FGN_EXPECTS(o.width >= 64 && o.height >= 64 && o.width <= 16384 && o.height <= 16384, "render: image size ",
              o.width, "x", o.height, " is out of range (64 to 16384 pixels a side)");
  FGN_EXPECTS(values.size() == fluid.size(), "render: ", values.size(), " values for ", fluid.size(), " particles");
  FGN_EXPECTS(l0 > 0, "render: l0 must be positive");
  Image img(o.width, o.height, 3, Rgba{250, 250, 252, 255});

  Camera cam;
  if (o.camera) {
    cam = *o.camera;
  } else {
    Aabb box;
    HostParticles pts = walls;
    if (pts.size() == 0)
      for (const Vec3& p : fluid) pts.push_back(p, {}, ParticleKind::fluid);
    if (pts.size() == 0) pts.push_back({}, {}, ParticleKind::fluid);
    pts.bounds(box.min, box.max);
    cam = default_camera(box, static_cast<double>(o.width) / o.height);
  }
  const View view(cam, o.width, o.height);

  double lo = o.range_lo, hi = o.range_hi;
  if (!std::isfinite(lo) || !std::isfinite(hi)) {
    lo = 0.0;
    hi = percentile(values, 0.99);
  }
  if (!(hi > lo)) hi = lo + 1.0;

  std::vector<Sprite> sprites;
  sprites.reserve(fluid.size() + walls.size());
  for (std::size_t i = 0; i < fluid.size(); ++i) {
    double sx, sy, depth;
    if (!std::isfinite(fluid[i].x) || !view.project(fluid[i], sx, sy, depth)) continue;
    const double t = (values[i] - lo) / (hi - lo);
    sprites.push_back({depth, sx, sy, 0.62 * l0 / depth * view.focal, field_colour(t), true});
  }
  if (o.show_walls && walls.size() > 0) {
    // Walls near the faces of the boundary's bounds (the container) are faint discs, so that the
    // fluid shows through them; walls further in (obstacles) are solid grey spheres.
    Vec3 blo, bhi;
    walls.bounds(blo, bhi);
    const float shell = 4.5f * l0;
    const auto near_faces = [&](Vec3 x) {
      return x.x < blo.x + shell || x.y < blo.y + shell || x.z < blo.z + shell || x.x > bhi.x - shell ||
             x.y > bhi.y - shell || x.z > bhi.z - shell;
    };
    for (std::size_t i = 0; i < walls.size(); ++i) {
      if (walls.kind[i] != ParticleKind::wall) continue;
      double sx, sy, depth;
      if (!view.project(walls.position[i], sx, sy, depth)) continue;
      if (near_faces(walls.position[i]))
        sprites.push_back({depth, sx, sy, 0.5 * l0 / depth * view.focal, Rgba{120, 125, 135, 28}, false});
      else
        sprites.push_back({depth, sx, sy, 0.6 * l0 / depth * view.focal, Rgba{175, 172, 165, 255}, true});
    }
  }
  std::sort(sprites.begin(), sprites.end(), [](const Sprite& a, const Sprite& b) { return a.depth > b.depth; });
  for (const Sprite& s : sprites) {
    if (s.sphere) {
      draw_sphere(img, s);
    } else {
      img.fill_circle(s.sx, s.sy, std::max(0.6, s.radius), s.colour);
    }
  }

  // Caption and colour bar.
  const int scale = o.height >= 900 ? 3 : 2;
  if (!o.title.empty()) img.draw_text(12, 10, o.title, Rgba{30, 30, 40, 255}, scale);
  const int bar_w = o.width / 4, bar_h = 6 * scale, bx = o.width - bar_w - 24, by = o.height - bar_h - 16 - 10 * scale;
  for (int x = 0; x < bar_w; ++x)
    img.fill_rect(bx + x, by, bx + x + 1, by + bar_h, field_colour(static_cast<double>(x) / (bar_w - 1)));
  // The field's name and unit above the bar, its range below the ends.
  char buf[96];
  const char* unit = o.field == ColourField::speed ? " (m/s)" : o.field == ColourField::pressure ? " (Pa)" : "";
  std::snprintf(buf, sizeof buf, "%s%s", to_string(o.field), unit);
  img.draw_text(bx, by - 10 * scale, buf, Rgba{30, 30, 40, 255}, scale);
  std::snprintf(buf, sizeof buf, "%.3g", lo);
  img.draw_text(bx, by + bar_h + 4, buf, Rgba{30, 30, 40, 255}, scale);
  std::snprintf(buf, sizeof buf, "%.3g", hi);
  img.draw_text(bx + bar_w - text_size(buf, scale).width, by + bar_h + 4, buf, Rgba{30, 30, 40, 255}, scale);
  return img;
}

}  // namespace fgn
