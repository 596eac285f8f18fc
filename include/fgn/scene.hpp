// Scenes: the JSON description of a simulation (geometry, physics, solver and output settings) and
// the particle set built from it. The format is documented in the README ("Scene files").
//
// Geometry lives on one lattice of spacing l0: lattice points are integer multiples of l0 (plus
// `lattice_origin`). Boxes are given by their physical faces, so a fluid box [0.025, 0.525] holds the
// lattice points 0.05 … 0.50 (10 particles of volume l0³ each). Boundary particles are layered by
// their depth below a surface, in units of l0: depth layer 1 … wall_layers are wall particles, the
// next dummy_layers are dummy particles, deeper points are left out (they never come within the MPS
// Laplacian radius 3.1 l0 of a fluid particle).
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "fgn/particles.hpp"
#include "fgn/vec3.hpp"

namespace fgn {

struct Aabb {
  Vec3 min, max;
};

struct PhysicalParameters {
  float l0 = 0.05f;                     // particle spacing, m
  float dt = 0.002f;                    // time step, s
  float density = 1000.f;               // rest density ρ0, kg/m³
  Vec3 gravity{0.f, 0.f, -9.8065f};     // m/s²
  float viscosity = 1.0e-6f;            // kinematic viscosity ν, m²/s
};

// Initial velocity of fluid particles.
struct VelocitySpec {
  enum class Type { constant, uniform_random } type = Type::constant;
  Vec3 value{};           // constant
  Vec3 min{}, max{};      // uniform_random: each component uniform in [min, max)
  std::uint64_t seed = 0; // uniform_random
};

struct FluidBlock {
  enum class Shape { box, sphere } shape = Shape::box;
  Aabb box{};                 // box: physical faces
  Vec3 center{};              // sphere
  float radius = 0.f;         // sphere
  std::optional<VelocitySpec> velocity;  // overrides the scene's initial_velocity
  bool cut_obstacles = false;            // carve out obstacle volumes instead of reporting an overlap
};

struct Obstacle {
  enum class Shape { box, cylinder, sphere } shape = Shape::box;
  Aabb box{};             // box: physical faces
  Vec3 center{};          // sphere: centre; cylinder: axis position (x, y), z unused
  float radius = 0.f;     // sphere, cylinder
  float z_min = 0.f, z_max = 0.f;  // cylinder (vertical axis): physical extent
  int wall_layers = 2;
  int dummy_layers = 2;
};

struct Container {
  bool present = false;
  Aabb interior{};        // physical faces of the fluid region
  int wall_layers = 2;
  int dummy_layers = 2;
  bool open_top = true;
};

// Settings of the MPS solver (DESIGN.md §3). Radii in units of l0.
struct MpsSettings {
  float re_number_density = 2.1f;  // number density, gradient, divergence, free surface
  float re_laplacian = 3.1f;       // viscosity and pressure Laplacian
  float collision_distance = 0.92f;
  float restitution = 0.2f;
  float surface_beta = 0.97f;      // free surface where n* < β n0
  float gamma = 0.2f;              // weight of the density term in the PPE source
  double cg_tolerance = 1e-5;
  bool cg_relative = true;         // tolerance on ‖r‖/‖b‖ (else on ‖r‖)
  int cg_max_iterations = 100;
  bool cg_jacobi = true;           // Jacobi preconditioner
  bool cg_warm_start = false;      // start CG from the previous step's pressure
};

struct FgnSettings {
  std::string model;  // model file; empty = the shipped default model
};

struct SolverSettings {
  enum class Type { mps, fgn } type = Type::mps;
  MpsSettings mps;
  FgnSettings fgn;
  float max_speed = 50.f;  // m/s: a faster particle means the run went bad and stops it
};

struct RunSettings {
  std::int64_t steps = 1000;       // number of time steps
};

struct OutputSettings {
  std::string path;                // trajectory file (HDF5); empty = <scene name>.h5 in the working directory
  std::int64_t every = 10;         // write a frame every this many steps (the initial state is frame 0)
};

struct Scene {
  std::string name;
  std::string description;
  std::string source;              // file the scene was read from ("" when built in code)
  PhysicalParameters physics;
  Vec3 lattice_origin{};
  Container container;
  std::vector<FluidBlock> fluid;
  std::vector<Obstacle> obstacles;
  VelocitySpec initial_velocity;
  std::optional<Aabb> domain;      // particles leaving it are removed; default: see scene_domain()
  SolverSettings solver;
  RunSettings run;
  OutputSettings output;
  // Particles given directly (a reference .npz scene); used instead of the geometry when set.
  std::optional<std::string> particles_file;
};

// Reads and validates a scene file. Errors name the file, the key path and the value.
Scene load_scene(const std::string& path);
// Parses a scene from JSON text (`origin` names it in error messages).
Scene parse_scene(const std::string& json_text, const std::string& origin);

// Builds the particles of a scene, ordered dummy, wall, fluid (see particles.hpp).
HostParticles build_particles(const Scene& scene);

// The region particles must stay in: the scene's domain, or the bounds of the boundary particles
// (grown by 4 l0 sideways and below and by their own height above, for open-top containers).
Aabb scene_domain(const Scene& scene, const HostParticles& particles);

// Reads a reference scene (.npz with arrays pos (N,3) float32, vel (N,3) float32, ptype (N,) int64
// with 1 fluid, 2 wall, 3 dummy), ordered dummy, wall, fluid.
HostParticles load_npz_particles(const std::string& path);

}  // namespace fgn
