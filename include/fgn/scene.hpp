// Scenes: the JSON description of a simulation (geometry, physics, solver and output settings) and
// the particle set built from it. The format is documented in docs/scene_format.md ("Scene files").
//
// Geometry lives on one lattice of spacing l0: lattice points are lattice_origin + l0 (i, j, k) for
// integers i, j, k. Boxes are given by their physical faces, so a fluid box [0.025, 0.525] holds the
// lattice points 0.05 … 0.50 (10 particles of volume l0³ each): a lattice point p is inside [min, max)
// on an axis when min − 10⁻⁴ l0 ≤ p < max − 10⁻⁴ l0. Boundary particles are layered by their depth
// below a surface, in units of l0: depth layer 1 … wall_layers are wall particles, the next
// dummy_layers are dummy particles, deeper points are left out (with 2 + 2 layers they never come
// within the MPS Laplacian radius 3.1 l0 of a fluid particle).
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "fgn/mesh.hpp"
#include "fgn/motion.hpp"
#include "fgn/particles.hpp"
#include "fgn/vec3.hpp"

namespace fgn {

// Axis-aligned box given by its two corners (physical faces for geometry; min < max on every axis).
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
  // uniform_random: component c of each particle is min.c + (max.c − min.c)·u with u ∈ [0, 1) taken
  // from a std::mt19937_64 seeded with `seed` as (next() >> 11)·2⁻⁵³; three draws (x, y, z) per
  // particle in particle order, so the result is the same with every standard library. min ≤ max
  // (min = max on an axis gives that constant).
  Vec3 min{}, max{};
  std::uint64_t seed = 0;
};

// A closed triangle mesh placed in the scene (docs/scene_format.md, "Meshes").
struct MeshSpec {
  std::string file;         // usable from the working directory (resolved against the scene file's folder)
  MeshTransform transform;  // scale, rotate, translate
};

struct FluidBlock {
  enum class Shape { box, sphere, mesh } shape = Shape::box;
  Aabb box{};                 // box: physical faces
  Vec3 center{};              // sphere: lattice points with |p − center| < radius
  float radius = 0.f;         // sphere
  MeshSpec mesh;              // mesh: lattice points inside the closed surface
  std::optional<VelocitySpec> velocity;  // overrides the scene's initial_velocity
  bool cut_obstacles = false;            // carve out obstacle volumes instead of reporting an overlap
};

struct Obstacle {
  enum class Shape { box, cylinder, sphere, mesh } shape = Shape::box;
  Aabb box{};             // box: physical faces
  Vec3 center{};          // sphere: centre; cylinder: axis position (x, y), z unused
  float radius = 0.f;     // sphere, cylinder
  // Cylinder (vertical axis): physical extent [z_min, z_max). Its particles are off the lattice:
  // rings at radius − (k + ½) l0 on every lattice level inside the extent (docs/scene_format.md).
  float z_min = 0.f, z_max = 0.f;
  // Mesh: boundary particles inside the closed surface (a solid), or outside it when `outside` (a
  // vessel whose inside holds the fluid); layered by their distance to the surface.
  MeshSpec mesh;
  bool outside = false;
  int wall_layers = 2;    // >= 1
  int dummy_layers = 2;   // >= 0
  Motion motion;          // prescribed motion (none: static)
};

struct Container {
  bool present = false;
  Aabb interior{};        // physical faces of the fluid region
  int wall_layers = 2;    // >= 1
  int dummy_layers = 2;   // >= 0
  bool open_top = true;   // no lid: the side walls end at the interior's top face
  Motion motion;          // prescribed motion (none: static)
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

// An inflow: layers of fluid particles on an l0 square lattice in the plane through `center` normal
// to `velocity`, a layer each time the previous one has travelled l0 at the emitter's speed (every
// l0/|velocity| s, the first at `start`, none after `end`), all moving at `velocity`. Disc: lattice
// points centre + l0 (i a + j b) with |p − centre| < radius (a, b unit vectors in the plane). Rect
// (velocity along a coordinate axis): the lattice of `size` (the extents along the two other axes,
// in x, y, z order) with points half a spacing inside its edges, like a box's faces.
struct Emitter {
  enum class Shape { disc, rect } shape = Shape::disc;
  Vec3 center{};
  Vec3 velocity{};  // m/s, not zero
  float radius = 0.f;
  float size[2] = {0.f, 0.f};
  double start = 0.0, end = 1e300;  // s
};

// An outflow: fluid particles inside the box are removed (and counted as drained).
struct Sink {
  Aabb box{};
};
inline constexpr std::size_t max_sinks = 4;
inline constexpr std::size_t max_emitters = 5;

// The particles of one emitter layer in the emitter's plane.
std::vector<Vec3> emitter_layer(const Emitter& e, float l0);
// How many layers the emitter has let out by time t (0 before start; the layer k leaves at
// start + k l0/|velocity|).
std::int64_t emitter_layers_by(const Emitter& e, float l0, double t);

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
  std::vector<Emitter> emitters;
  std::vector<Sink> sinks;
  VelocitySpec initial_velocity;
  std::optional<Aabb> domain;      // particles leaving it are removed; default: see scene_domain()
  SolverSettings solver;
  RunSettings run;
  OutputSettings output;
  // Particles given directly (a reference .npz scene); used instead of the geometry when set. A
  // relative path in the file is resolved against the scene file's folder when the scene is read,
  // so this holds a path usable from the working directory.
  std::optional<std::string> particles_file;

  // What messages about the scene name it by: its file, or its name when it was built in code.
  const std::string& origin() const { return source.empty() ? name : source; }
};

// Moving boundaries: the container (when it moves) and then the moving obstacles in order are the
// scene's moving bodies 1, 2, …; at most max_moving_bodies of them.
inline constexpr std::size_t max_moving_bodies = 16;
std::vector<Motion> moving_bodies(const Scene& scene);
bool has_moving_boundaries(const Scene& scene);

// The boundary particles of a scene as build_particles places them at t = 0 (same order), each with
// its moving body (0: static, k: moving_bodies(scene)[k − 1]). Where a moving body's lattice point
// coincides with another shape's, the point belongs to the shape built first (the container, then
// the obstacles in order).
struct BoundaryBodies {
  std::vector<Vec3> position;
  std::vector<ParticleKind> kind;
  std::vector<std::uint8_t> body;
};
BoundaryBodies build_boundary_bodies(const Scene& scene);
// The scene's boundary at time t (s), with the moving bodies' particles placed and at their bodies'
// velocities (the solvers' placement, on the host), from its build_boundary_bodies().
HostParticles boundary_at_time(const Scene& scene, const BoundaryBodies& bodies, double t);

// Fluid particles the scene's emitters let in over the first `steps` steps.
std::size_t emitted_in_steps(const Scene& scene, std::int64_t steps);

// The scene's walls that are one particle thick somewhere, one line each naming it: a container or
// obstacle with a single particle layer (wall_layers + dummy_layers = 1), a box obstacle less than
// 2 l0 across an axis, a cylinder or sphere of radius under 2 l0. Fluid particles pass through such
// a wall between its particles (`fgn stress hard`, thin_plate: hundreds with both solvers, none
// through the same plate two particles thick). Empty when every wall is at least two particles thick.
std::vector<std::string> thin_wall_warnings(const Scene& scene);

// Reads and validates a scene file. Errors (fgn::Error) name the file, the key path and the value.
Scene load_scene(const std::string& path);
// Parses and validates a scene from JSON text. `origin` names it in error messages, becomes
// Scene::source, gives the default name (its stem) and the folder particles_file is relative to.
Scene parse_scene(const std::string& json_text, const std::string& origin);

// Builds the particles of a scene, ordered dummy, wall, fluid (see particles.hpp): the container,
// the obstacles in order and the fluid blocks in order, each in lattice order (z, then y, then x
// fastest), then stably sorted by kind. Throws fgn::Error, naming the key path, for fluid outside
// the container interior, fluid overlapping an obstacle or another block, and shapes without points.
HostParticles build_particles(const Scene& scene);

// The region particles must stay in: the scene's domain, or the bounds of the boundary particles
// grown by 4 l0 on x, y and below and by their own height (at least 4 l0) above, so that an open-top
// splash is not removed at once; with no boundary particles, the fluid bounds grown by 10 l0. The
// bounds of a moving body are those it sweeps over its whole motion.
Aabb scene_domain(const Scene& scene, const HostParticles& particles);

// Reads a reference scene (.npz with arrays pos (N,3) float32, vel (N,3) float32, ptype (N,) int64
// with 1 fluid, 2 wall, 3 dummy), ordered dummy, wall, fluid. Entries may be stored or deflated;
// C and Fortran order are read; float64 positions and other integer ptype widths are converted; vel
// may be absent (zero). A missing, truncated or malformed file throws fgn::Error naming the file.
HostParticles load_npz_particles(const std::string& path);

}  // namespace fgn
