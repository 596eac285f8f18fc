// `fgn scene info FILE`: what a scene file builds — particle counts, bounds, domain and the MPS
// constants (n0, n0_lap, λ) of its initial lattice — without running it.
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cstdlib>
#include <iomanip>
#include <iostream>
#include <memory>
#include <sstream>
#include <string>

#include "cli/commands.hpp"
#include "fgn/error.hpp"
#include "fgn/mps_constants.hpp"
#include "fgn/scene.hpp"

namespace fgn::cli {
namespace {

struct SceneInfo {
  Scene scene;
  HostParticles particles;
  ParticleCounts counts;
  Aabb all{}, fluid{}, domain{};
  bool have_constants = false;
  LatticeConstants constants;
};

// Bounds of the fluid: the fluid is the suffix [boundary, size) of the sorted particles.
Aabb fluid_bounds(const HostParticles& p, const ParticleCounts& c) {
  if (c.fluid == 0) return {};
  Aabb b{p.position[c.boundary()], p.position[c.boundary()]};
  for (std::size_t i = c.boundary(); i < p.size(); ++i) {
    const Vec3 x = p.position[i];
    b.min = {std::min(b.min.x, x.x), std::min(b.min.y, x.y), std::min(b.min.z, x.z)};
    b.max = {std::max(b.max.x, x.x), std::max(b.max.y, x.y), std::max(b.max.z, x.z)};
  }
  return b;
}

SceneInfo gather(const std::string& file) {
  SceneInfo info;
  info.scene = load_scene(file);
  info.particles = build_particles(info.scene);
  info.counts = info.particles.counts();
  info.particles.bounds(info.all.min, info.all.max);
  info.fluid = fluid_bounds(info.particles, info.counts);
  info.domain = scene_domain(info.scene, info.particles);
  if (info.counts.fluid > 0) {
    const MpsSettings& mps = info.scene.solver.mps;
    info.constants = compute_lattice_constants(info.particles, info.scene.physics.l0, mps.re_number_density,
                                               mps.re_laplacian);
    info.have_constants = true;
  }
  return info;
}

std::string vec(Vec3 v) {
  std::ostringstream os;
  os << std::setprecision(6) << "(" << v.x << ", " << v.y << ", " << v.z << ")";
  return os.str();
}
std::string box(const Aabb& b) { return vec(b.min) + " .. " + vec(b.max); }
// Floats as their shortest decimal (7 significant digits), so 2.2f prints as 2.2, not 2.200000047683716.
double decimal(float f) { return std::strtod(detail::concat(std::setprecision(7), f).c_str(), nullptr); }
nlohmann::json vec_json(Vec3 v) { return nlohmann::json::array({decimal(v.x), decimal(v.y), decimal(v.z)}); }
nlohmann::json box_json(const Aabb& b) { return {{"min", vec_json(b.min)}, {"max", vec_json(b.max)}}; }

// "container: path of 5 keyframes", "obstacles[1]: rotation (steady)", … for each moving body.
std::vector<std::string> motions_of(const Scene& s) {
  const auto describe = [](const Motion& m) {
    std::string d;
    if (m.translation == Motion::Translation::path) d = "path of " + std::to_string(m.path.size()) + " keyframes";
    if (m.translation == Motion::Translation::oscillation) d = "oscillation";
    if (m.rotation != Motion::Rotation::none)
      d += std::string(d.empty() ? "" : " + ") + (m.rotation == Motion::Rotation::steady ? "steady rotation" : "oscillating rotation");
    return d;
  };
  std::vector<std::string> out;
  if (s.container.present && s.container.motion.moves()) out.push_back("container: " + describe(s.container.motion));
  for (std::size_t j = 0; j < s.obstacles.size(); ++j)
    if (s.obstacles[j].motion.moves())
      out.push_back("obstacles[" + std::to_string(j) + "]: " + describe(s.obstacles[j].motion));
  return out;
}

std::string source_of_particles(const Scene& s) {
  return s.particles_file ? "file " + *s.particles_file : std::string("geometry");
}

void print_text(const SceneInfo& info) {
  const Scene& s = info.scene;
  const ParticleCounts& c = info.counts;
  std::cout << "scene:       " << s.name << "\n"
            << "source:      " << s.source << "\n";
  if (!s.description.empty()) std::cout << "description: " << s.description << "\n";
  std::cout << "particles:   " << source_of_particles(s) << "\n"
            << "  fluid      " << c.fluid << "\n"
            << "  wall       " << c.wall << "\n"
            << "  dummy      " << c.dummy << "\n"
            << "  total      " << c.total() << "\n"
            << "bounds:      " << box(info.all) << " m\n";
  if (c.fluid > 0) std::cout << "fluid:       " << box(info.fluid) << " m\n";
  std::cout << "domain:      " << box(info.domain) << " m" << (s.domain ? " (given)" : " (derived)") << "\n"
            << "physics:     l0 " << s.physics.l0 << " m, dt " << s.physics.dt << " s, density " << s.physics.density
            << " kg/m^3, viscosity " << s.physics.viscosity << " m^2/s, gravity " << vec(s.physics.gravity) << "\n"
            << "solver:      " << (s.solver.type == SolverSettings::Type::mps ? "mps" : "fgn") << ", "
            << s.run.steps << " steps, a frame every " << s.output.every << "\n";
  for (const std::string& m : motions_of(s)) std::cout << "moving:      " << m << "\n";
  for (const std::string& w : thin_wall_warnings(s)) std::cout << "warning:     " << w << "\n";
  if (info.have_constants) {
    const LatticeConstants& k = info.constants;
    const double l0 = s.physics.l0;
    const Vec3 ref = info.particles.position[k.reference_particle];
    std::cout << "lattice:     n0 " << detail::concat(std::fixed, std::setprecision(6), k.n0) << " (re "
              << s.solver.mps.re_number_density << " l0), n0_lap " << detail::concat(std::fixed, std::setprecision(6), k.n0_lap)
              << " (re " << s.solver.mps.re_laplacian << " l0)\n"
              << "             lambda " << detail::concat(std::setprecision(6), k.lambda) << " m^2 = "
              << detail::concat(std::fixed, std::setprecision(6), k.lambda / (l0 * l0))
              << " l0^2 (sum r^2 w / sum w at particle " << k.reference_particle << ", " << vec(ref) << ")\n";
  } else {
    std::cout << "lattice:     no fluid particles, no n0\n";
  }
}

void print_json(const SceneInfo& info) {
  const Scene& s = info.scene;
  const ParticleCounts& c = info.counts;
  nlohmann::json j = {
      {"name", s.name},
      {"source", s.source},
      {"particles_from", s.particles_file ? *s.particles_file : std::string("geometry")},
      {"counts", {{"fluid", c.fluid}, {"wall", c.wall}, {"dummy", c.dummy}, {"total", c.total()}}},
      {"bounds", box_json(info.all)},
      {"domain", box_json(info.domain)},
      {"domain_given", s.domain.has_value()},
      {"l0", decimal(s.physics.l0)},
      {"dt", decimal(s.physics.dt)},
      {"steps", s.run.steps},
  };
  if (c.fluid > 0) j["fluid_bounds"] = box_json(info.fluid);
  j["moving"] = motions_of(s);
  j["warnings"] = thin_wall_warnings(s);
  if (info.have_constants) {
    const LatticeConstants& k = info.constants;
    const double l0 = s.physics.l0;
    j["lattice"] = {{"re_number_density", decimal(s.solver.mps.re_number_density)},
                    {"re_laplacian", decimal(s.solver.mps.re_laplacian)},
                    {"n0", k.n0},
                    {"n0_lap", k.n0_lap},
                    {"lambda", k.lambda},
                    {"lambda_over_l0_squared", k.lambda / (l0 * l0)},
                    {"reference_particle", k.reference_particle}};
  }
  std::cout << j.dump(2) << "\n";
}

}  // namespace

void add_scene_command(CLI::App& app) {
  auto* scene = app.add_subcommand("scene", "Inspect scene files");
  scene->require_subcommand(1);
  auto* info = scene->add_subcommand("info", "Build a scene's particles and report counts, bounds, domain and n0/lambda");
  auto file = std::make_shared<std::string>();
  auto json = std::make_shared<bool>(false);
  info->add_option("FILE", *file, "Scene file (JSON)")->required();
  info->add_flag("--json", *json, "Print a JSON object instead of text");
  info->callback([file, json] {
    const SceneInfo s = gather(*file);
    if (*json) print_json(s);
    else print_text(s);
  });
}

}  // namespace fgn::cli
