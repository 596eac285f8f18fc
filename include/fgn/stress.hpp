// Stress tests of the solvers (`fgn stress`): long rollouts checked every few steps for the failures
// users of particle solvers meet — blow-ups (non-finite values, runaway speed), particles leaking
// through walls, particles lost, energy created, density drifting — a time-step sweep for the
// largest stable dt, and hard cases (impacts, thin walls, empty and tiny scenes, physics beyond the
// training range).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "fgn/context.hpp"
#include "fgn/nn/model.hpp"
#include "fgn/scene.hpp"
#include "fgn/span.hpp"
#include "fgn/vec3.hpp"

namespace fgn {

// Which solver a stress run uses. FGN needs `model` (not owned; must outlive the run).
struct StressSolver {
  SolverSettings::Type type = SolverSettings::Type::mps;
  const nn::FgnModel* model = nullptr;
  std::string model_path;
  bool guard = false;
};

// The pass/fail bounds of a rollout.
struct StressBounds {
  // Total energy of the fluid per unit mass, E = Σ (½|u|² − g·x), may not exceed its initial value by
  // more than this fraction of the fluid's initial potential energy above the container floor
  // (N |g| h̄, h̄ the mean initial height above the floor).
  double energy_growth = 0.05;
  // Mean |n/n0 − 1| over fluid particles in the bulk (n ≥ β n0) at every check.
  double interior_density_deviation = 0.10;
};

struct StressCheck {  // one check of a rollout
  std::int64_t step = 0;
  double time = 0;
  std::size_t fluid = 0, removed = 0, emitted = 0;  // removed: left the domain or drained by sinks
  std::size_t outside = 0;        // fluid particles outside the container's interior (through a wall)
  // Of the particles outside an open-top container, those that had been above the walls' top since
  // the start (splashed over the walls, not through them; tracked every step); not in `outside`.
  std::size_t over_top = 0;
  // Fluid particles seen in a static obstacle's wall since the start (path_into_obstacle, tracked
  // every step).
  std::size_t into_obstacles = 0;
  double max_speed = 0;           // m/s
  double energy = 0;              // J/kg summed over fluid particles
  double interior_density_deviation = 0;
};

struct StressRun {
  std::string scene, solver;
  double dt = 0;
  std::int64_t steps_planned = 0, steps_done = 0;
  double seconds = 0;             // wall time of the stepping
  bool stable = true;             // no SimulationError
  std::string failure;            // the SimulationError's message
  std::size_t fluid_initial = 0, fluid_final = 0, removed = 0;
  std::size_t max_outside = 0;    // worst check
  std::size_t max_over_top = 0;   // worst check (splashes over an open top; not a failure)
  std::uint64_t contained = 0;    // put back from inside a container wall by the solvers, all steps
  std::size_t into_obstacles = 0;  // fluid particles seen in a static obstacle's wall (the last check)
  double max_speed = 0;
  double energy_growth = 0;       // max over checks of (E − E0) / (N |g| h̄)
  bool energy_checked = true;     // false where moving boundaries do work on the fluid (no bound then)
  double max_interior_density_deviation = 0;
  bool count_conserved = true;    // fluid + removed == initial fluid at every check
  std::vector<StressCheck> checks;
  // Stable, nothing through a wall or into an obstacle, the count conserved, energy and density
  // within the bounds.
  bool passed(const StressBounds& b) const;
  std::string verdict(const StressBounds& b) const;  // "pass" or what failed
};

// Fluid particles more than l0/2 outside the container's interior (through a wall; the open top does
// not count); 0 for a scene without a container.
std::size_t fluid_outside_container(const Scene& scene, Span<const Vec3> x);
// Whether a fluid particle moving from `from` to `to` in one step has gone into a static obstacle's
// wall: the path meets the obstacle's core, its shape shrunk by l0/2 (the centres of its outermost
// particle layer), where a box thinner than l0 along an axis collapses to its mid-plane (a plate one
// particle thick is crossed, not entered). Boxes are checked along the whole path; cylinders and
// spheres, at least l0 across, at its end. Meshes and moving obstacles are not checked
// (obstacle_checked).
bool obstacle_checked(const Obstacle& o);
bool path_into_obstacle(const Obstacle& o, float l0, Vec3 from, Vec3 to);
// Σ_i (½|u_i|² − g·x_i) over the particles, J/kg.
double fluid_energy(const Vec3& gravity, Span<const Vec3> x, Span<const Vec3> u);

// Runs `steps` steps of `scene` with the solver, checking the state every `check_every` steps (and
// at the start and end) on the host. A run that goes unstable ends there (stable = false) — the
// rollout's result, not an exception. Other errors (bad scene, device) propagate.
StressRun stress_rollout(Context& ctx, const Scene& scene, const StressSolver& solver, std::int64_t steps,
                         std::int64_t check_every);

// The time-step sweep: the scene run for `sim_time` seconds at each dt, largest dt first stable.
struct DtSweepRow {
  double dt = 0;
  StressRun run;
};
std::vector<DtSweepRow> dt_sweep(Context& ctx, const Scene& scene, const StressSolver& solver,
                                 const std::vector<double>& dts, double sim_time);

// The hard cases, built from `base` (a scene at the model's l0 with a container; its fluid is
// replaced): each has a name, what it tests and the scene.
struct HardCase {
  std::string name, what;
  Scene scene;
};
std::vector<HardCase> hard_cases(const Scene& base, bool quick);

}  // namespace fgn
