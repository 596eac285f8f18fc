// Pictures of particle states: fluid particles as shaded spheres coloured by a field (speed,
// pressure, number density), wall particles as faint discs, seen through a perspective camera.
#pragma once

#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "fgn/image.hpp"
#include "fgn/particles.hpp"
#include "fgn/scene.hpp"
#include "fgn/vec3.hpp"

namespace fgn {

struct Camera {
  Vec3 eye{}, target{};
  Vec3 up{0.f, 0.f, 1.f};
  double fov_deg = 30.0;  // vertical field of view
};

// A camera looking at the box from the front, right and above, far enough to see all of it.
Camera default_camera(const Aabb& box, double aspect, double fov_deg = 30.0);

enum class ColourField { speed, pressure, density };
const char* to_string(ColourField f);
ColourField parse_colour_field(const std::string& name);  // "speed", "pressure", "density"

struct RenderOptions {
  int width = 1280, height = 720;
  ColourField field = ColourField::speed;
  // Colour range of the field; both NaN: from the values (0 to their 99th percentile).
  double range_lo = std::numeric_limits<double>::quiet_NaN(), range_hi = std::numeric_limits<double>::quiet_NaN();
  bool show_walls = true;
  std::optional<Camera> camera;  // unset: default_camera of the walls' (else the fluid's) bounds
  std::string title;             // top-left caption
};

// The colour ramp of renders (dark blue → light blue → white → orange), t in [0, 1].
Rgba field_colour(double t);

// values: one per fluid particle (the field to colour by); walls: wall and dummy particles (only walls
// are drawn); l0 sets the sphere size.
Image render_particles(const std::vector<Vec3>& fluid, const std::vector<float>& values, const HostParticles& walls,
                       float l0, const RenderOptions& options);

}  // namespace fgn
