// Stress rollouts, the time-step sweep and the hard cases (fgn/stress.hpp).
#include "fgn/stress.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <memory>
#include <sstream>
#include <unordered_set>
#include <vector>

#include "fgn/detail/runtime.hpp"
#include "fgn/error.hpp"
#include "fgn/evaluation.hpp"
#include "fgn/fgn_solver.hpp"
#include "fgn/mps.hpp"

namespace fgn {

bool StressRun::passed(const StressBounds& b) const { return verdict(b) == "pass"; }

std::string StressRun::verdict(const StressBounds& b) const {
  std::vector<std::string> why;
  if (!stable) why.push_back("unstable");
  if (max_outside > 0) why.push_back(std::to_string(max_outside) + " through a wall");
  if (into_obstacles > 0) why.push_back(std::to_string(into_obstacles) + " into an obstacle");
  if (!count_conserved) why.push_back("particles lost");
  if (energy_checked && energy_growth > b.energy_growth) why.push_back("energy grew");
  if (max_interior_density_deviation > b.interior_density_deviation) why.push_back("density drifted");
  if (why.empty()) return "pass";
  std::string s = "FAIL:";
  for (std::size_t k = 0; k < why.size(); ++k) s += (k ? ", " : " ") + why[k];
  return s;
}

namespace {
// More than l0/2 outside the container's interior (the open top does not count).
bool outside_container(const Scene& scene, Vec3 p) {
  const float margin = 0.5f * scene.physics.l0;
  const Aabb& in = scene.container.interior;
  return p.x < in.min.x - margin || p.x > in.max.x + margin || p.y < in.min.y - margin || p.y > in.max.y + margin ||
         p.z < in.min.z - margin || (!scene.container.open_top && p.z > in.max.z + margin);
}
}  // namespace

std::size_t fluid_outside_container(const Scene& scene, Span<const Vec3> x) {
  if (!scene.container.present) return 0;
  std::size_t n = 0;
  for (const Vec3& p : x) n += outside_container(scene, p) ? 1 : 0;
  return n;
}

namespace {
float axis(const Vec3& v, int k) { return k == 0 ? v.x : k == 1 ? v.y : v.z; }
}  // namespace

bool obstacle_checked(const Obstacle& o) { return o.shape != Obstacle::Shape::mesh && !o.motion.moves(); }

bool path_into_obstacle(const Obstacle& o, float l0, Vec3 from, Vec3 to) {
  if (!obstacle_checked(o)) return false;
  const float h = 0.5f * l0;
  // [lo, hi] shrunk by h, or its midpoint where that would invert it.
  const auto core = [h](float lo, float hi, float& a, float& b) {
    a = lo + h;
    b = hi - h;
    if (a > b) a = b = 0.5f * (lo + hi);
  };
  switch (o.shape) {
    case Obstacle::Shape::box: {
      float t0 = 0.f, t1 = 1.f;  // the part of the path inside the core (slabs, bounds included)
      for (int k = 0; k < 3; ++k) {
        float lo, hi;
        core(axis(o.box.min, k), axis(o.box.max, k), lo, hi);
        const float a = axis(from, k), d = axis(to, k) - a;
        if (d == 0.f) {
          if (a < lo || a > hi) return false;
          continue;
        }
        float ta = (lo - a) / d, tb = (hi - a) / d;
        if (ta > tb) std::swap(ta, tb);
        t0 = std::max(t0, ta);
        t1 = std::min(t1, tb);
        if (t0 > t1) return false;
      }
      return true;
    }
    case Obstacle::Shape::cylinder: {
      float z0, z1;
      core(o.z_min, o.z_max, z0, z1);
      const float r = std::max(0.f, o.radius - h), dx = to.x - o.center.x, dy = to.y - o.center.y;
      return to.z >= z0 && to.z <= z1 && dx * dx + dy * dy <= r * r;
    }
    case Obstacle::Shape::sphere: {
      const float r = std::max(0.f, o.radius - h);
      const Vec3 d = to - o.center;
      return dot(d, d) <= r * r;
    }
    default: return false;
  }
}

double fluid_energy(const Vec3& gravity, Span<const Vec3> x, Span<const Vec3> u) {
  double e = 0;
  for (std::size_t i = 0; i < x.size(); ++i)
    e += 0.5 * static_cast<double>(dot(u[i], u[i])) - static_cast<double>(dot(gravity, x[i]));
  return e;
}

namespace {

// The state measures of one check, from the solver's particles on the host.
struct Observer {
  const Scene& scene;
  LatticeConstants lattice;
  float floor_z = 0;
  Vec3 g;
  // Open-top containers: the ids of fluid particles seen above the walls' top (after any step).
  std::unordered_set<std::uint32_t> over_top;
  // The scene's obstacles that path_into_obstacle checks; the ids of fluid particles seen in their
  // walls, and each particle's position after the step before (by id; `seen` marks those known: a
  // particle's first step is judged by where it ends).
  std::vector<Obstacle> obstacles;
  std::unordered_set<std::uint32_t> into_obstacles;
  std::vector<Vec3> last;
  std::vector<char> seen;

  Observer(const Scene& s, Vec3 gravity) : scene(s), g(gravity) {
    for (const Obstacle& o : s.obstacles)
      if (obstacle_checked(o)) obstacles.push_back(o);
  }

  bool tracks_over_top() const { return scene.container.present && scene.container.open_top; }

  // Points in the container's own frame (where the scene builds it) at one time: a moving
  // container's fluid is judged against the walls where they are.
  struct ContainerFrame {
    bool moves;
    RigidPose pose;
    Vec3 operator()(Vec3 x) const { return moves ? pose.to_body(x) : x; }
  };
  ContainerFrame container_frame(double time) const {
    const Motion& m = scene.container.motion;
    return {m.moves(), m.moves() ? motion_pose(m, time) : RigidPose{}};
  }

  // After every step: the fluid particles now above the walls' top, and those whose path over the
  // step went into an obstacle's wall.
  void track(const ParticleSet& ps, double time) {
    if (!tracks_over_top() && obstacles.empty()) return;
    const std::size_t first = ps.fluid_begin(), n = ps.fluid_count();
    std::vector<Vec3> x(n);
    std::vector<std::uint32_t> id(n);
    if (n > 0) {
      detail::copy_bytes(x.data(), MemorySpace::host, ps.position.data() + first, ps.space(), n * sizeof(Vec3));
      detail::copy_bytes(id.data(), MemorySpace::host, ps.id.data() + first, ps.space(), n * sizeof(std::uint32_t));
    }
    if (!obstacles.empty()) {
      for (std::size_t i = 0; i < n; ++i) {
        const std::uint32_t k = id[i];
        if (k >= last.size()) {
          last.resize(static_cast<std::size_t>(k) + 1);
          seen.resize(static_cast<std::size_t>(k) + 1, 0);
        }
        const Vec3 from = seen[k] ? last[k] : x[i];
        for (const Obstacle& o : obstacles)
          if (path_into_obstacle(o, scene.physics.l0, from, x[i])) {
            into_obstacles.insert(k);
            break;
          }
        last[k] = x[i];
        seen[k] = 1;
      }
    }
    if (!tracks_over_top()) return;
    const float top = scene.container.interior.max.z + 0.5f * scene.physics.l0;
    const ContainerFrame frame = container_frame(time);
    for (std::size_t i = 0; i < n; ++i)
      if (frame(x[i]).z > top) over_top.insert(id[i]);
  }

  StressCheck check(const ParticleSet& ps, std::int64_t step, double time, std::size_t removed,
                    std::size_t emitted) const {
    const HostParticles h = ps.to_host();
    StressCheck c;
    c.step = step;
    c.time = time;
    c.removed = removed;
    c.emitted = emitted;
    c.into_obstacles = into_obstacles.size();
    const std::size_t first = h.counts().boundary();
    c.fluid = h.size() - first;
    std::vector<Vec3> x(h.position.begin() + static_cast<std::ptrdiff_t>(first), h.position.end());
    std::vector<Vec3> u(h.velocity.begin() + static_cast<std::ptrdiff_t>(first), h.velocity.end());
    const Span<const Vec3> xs(x.data(), x.size()), us(u.data(), u.size());
    c.energy = fluid_energy(g, xs, us);
    if (scene.container.present) {
      std::vector<std::uint32_t> id;
      if (tracks_over_top()) {
        id.resize(h.size());
        ps.id.copy_to_host(id.data());
      }
      // Outside the walls: over the top when the particle was seen above them, else through them.
      const ContainerFrame frame = container_frame(time);
      for (std::size_t i = 0; i < x.size(); ++i) {
        if (!outside_container(scene, frame(x[i]))) continue;
        if (!id.empty() && over_top.count(id[first + i])) {
          ++c.over_top;
        } else {
          ++c.outside;
        }
      }
    }
    for (const Vec3& v : u) c.max_speed = std::max(c.max_speed, static_cast<double>(norm(v)));
    HostParticles boundary;
    for (std::size_t i = 0; i < first; ++i) boundary.push_back(h.position[i], h.velocity[i], h.kind[i]);
    c.interior_density_deviation =
        field_metrics(scene, lattice, boundary, Span<const Vec3>(x.data(), x.size()), Span<const Vec3>(u.data(), u.size()))
            .interior_density_deviation_mean;
    return c;
  }
};

template <class Solver>
void roll(Solver& solver, Observer& obs, std::int64_t steps, std::int64_t check_every, StressRun& run) {
  const auto take = [&] {
    const StressCheck c = obs.check(solver.particles(), solver.steps_taken(), solver.time(), solver.last_stats().removed,
                                    solver.last_stats().emitted);
    run.checks.push_back(c);
  };
  take();
  double seconds = 0;
  for (std::int64_t s = 0; s < steps; ++s) {
    const auto t0 = std::chrono::steady_clock::now();
    try {
      solver.step();
    } catch (const SimulationError& e) {
      run.stable = false;
      run.failure = e.what();
      break;
    }
    seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    ++run.steps_done;
    run.contained += solver.last_stats().contained;
    obs.track(solver.particles(), solver.time());
    if ((s + 1) % check_every == 0 || s + 1 == steps) take();
  }
  run.seconds = seconds;
}

}  // namespace

StressRun stress_rollout(Context& ctx, const Scene& scene, const StressSolver& solver, std::int64_t steps,
                         std::int64_t check_every) {
  FGN_EXPECTS(steps >= 0, "stress: the number of steps must not be negative (got ", steps, ")");
  FGN_EXPECTS(check_every >= 1, "stress: the check interval must be at least 1 step (got ", check_every, ")");
  const HostParticles initial = build_particles(scene);
  StressRun run;
  run.scene = scene.name;
  run.solver = solver.type == SolverSettings::Type::fgn ? "FGN" : "MPS";
  run.dt = scene.physics.dt;
  run.steps_planned = steps;
  run.fluid_initial = initial.counts().fluid;
  Observer obs(scene, scene.physics.gravity);
  Vec3 lo, hi;
  initial.bounds(lo, hi);
  obs.floor_z = scene.container.present ? scene.container.interior.min.z : lo.z;
  if (solver.type == SolverSettings::Type::fgn) {
    FGN_EXPECTS(solver.model != nullptr, "stress: an FGN run needs a model");
    nn::check_model_for_scene(*solver.model, solver.model_path, scene);
    FgnSolver s(ctx, scene, initial, *solver.model, solver.model_path);
    s.set_guard(solver.guard);
    obs.lattice = s.lattice();
    roll(s, obs, steps, check_every, run);
  } else {
    MpsSolver s(ctx, scene, initial);
    s.set_guard(solver.guard);
    obs.lattice = s.lattice();
    roll(s, obs, steps, check_every, run);
  }
  // Summaries over the checks.
  const StressCheck& c0 = run.checks.front();
  const bool moving = has_moving_boundaries(scene);
  run.energy_checked = !moving;
  double mean_height = 0;
  for (std::size_t i = initial.counts().boundary(); i < initial.size(); ++i)
    mean_height += static_cast<double>(initial.position[i].z - obs.floor_z);
  const double g = static_cast<double>(norm(scene.physics.gravity));
  const double scale = std::max(1e-12, g * std::max(mean_height, 0.5 * initial.counts().fluid * scene.physics.l0));
  for (const StressCheck& c : run.checks) {
    run.max_outside = std::max(run.max_outside, c.outside);
    run.max_over_top = std::max(run.max_over_top, c.over_top);
    run.max_speed = std::max(run.max_speed, c.max_speed);
    run.max_interior_density_deviation = std::max(run.max_interior_density_deviation, c.interior_density_deviation);
    if (c.fluid + c.removed != run.fluid_initial + c.emitted) run.count_conserved = false;
    // Energy may only be compared while no particle has left or come in (each takes or brings its
    // energy), and not at all where moving boundaries do work on the fluid.
    if (moving) continue;
    if (c.removed == 0 && c.emitted == 0) run.energy_growth = std::max(run.energy_growth, (c.energy - c0.energy) / scale);
  }
  run.fluid_final = run.checks.back().fluid;
  run.into_obstacles = run.checks.back().into_obstacles;
  run.removed = run.checks.back().removed;
  return run;
}

std::vector<DtSweepRow> dt_sweep(Context& ctx, const Scene& scene, const StressSolver& solver,
                                 const std::vector<double>& dts, double sim_time) {
  std::vector<DtSweepRow> rows;
  for (const double dt : dts) {
    Scene s = scene;
    s.physics.dt = static_cast<float>(dt);
    const auto steps = static_cast<std::int64_t>(std::llround(sim_time / dt));
    DtSweepRow r;
    r.dt = dt;
    r.run = stress_rollout(ctx, s, solver, steps, std::max<std::int64_t>(1, steps / 10));
    rows.push_back(r);
  }
  return rows;
}

std::vector<HardCase> hard_cases(const Scene& base, bool quick) {
  FGN_EXPECTS(base.container.present, "stress: the hard cases are built in a scene with a container (", base.name, ")");
  const float l0 = base.physics.l0;
  const Aabb in = base.container.interior;
  const Vec3 size = in.max - in.min;
  // A block of fluid: fractions of the container along each axis, snapped to the lattice faces.
  const auto block = [&](float x0, float x1, float y0, float y1, float z0, float z1) {
    const auto snap = [&](float lo, float f) { return lo + std::round(f / l0) * l0; };
    FluidBlock b;
    b.box = {{snap(in.min.x, x0 * size.x), snap(in.min.y, y0 * size.y), snap(in.min.z, z0 * size.z)},
             {snap(in.min.x, x1 * size.x), snap(in.min.y, y1 * size.y), snap(in.min.z, z1 * size.z)}};
    return b;
  };
  const float side = quick ? 0.25f : 0.4f;
  std::vector<HardCase> out;
  {
    HardCase h{"impact_10ms", "a fluid block thrown at the side wall at 10 m/s", base};
    h.scene.fluid = {block(0.3f, 0.3f + side, 0.f, 1.f, 0.f, side)};
    VelocitySpec v;
    v.value = {10.f, 0.f, 0.f};
    h.scene.fluid[0].velocity = v;
    out.push_back(h);
  }
  {
    HardCase h{"thin_plate", "a dam collapse onto a plate one wall particle thick, no dummy layer", base};
    h.scene.fluid = {block(0.f, side, 0.f, 1.f, 0.f, 2 * side > 1 ? 1.f : 2 * side)};
    Obstacle o;
    o.shape = Obstacle::Shape::box;
    const float x = in.min.x + std::round(0.6f * size.x / l0) * l0;
    o.box = {{x, in.min.y, in.min.z}, {x + l0, in.max.y, in.min.z + std::round(0.3f * size.z / l0) * l0}};
    o.wall_layers = 1;
    o.dummy_layers = 0;
    h.scene.obstacles = {o};
    out.push_back(h);
    // The same plate two particles thick: the thinnest wall without gaps between its particles.
    HardCase two{"plate_two_layers", "the same dam collapse onto a plate two particles thick (1 wall + 1 dummy layer)",
                 h.scene};
    o.box.max.x = x + 2 * l0;
    o.dummy_layers = 1;
    two.scene.obstacles = {o};
    out.push_back(two);
  }
  {
    HardCase h{"no_fluid", "a container without fluid", base};
    h.scene.fluid.clear();
    out.push_back(h);
  }
  {
    HardCase h{"single_particle", "one fluid particle falling into the container", base};
    FluidBlock b = block(0.5f, 0.5f, 0.5f, 0.5f, 0.5f, 0.5f);
    b.box.max = b.box.min + Vec3{l0, l0, l0};
    h.scene.fluid = {b};
    out.push_back(h);
  }
  {
    HardCase h{"leaving_the_domain", "fluid thrown up out of the open top: removed and counted", base};
    h.scene.fluid = {block(0.3f, 0.3f + side, 0.f, 1.f, 0.f, side)};
    VelocitySpec v;
    v.value = {0.f, 0.f, 15.f};
    h.scene.fluid[0].velocity = v;
    h.scene.domain = Aabb{in.min - Vec3{4 * l0, 4 * l0, 4 * l0}, in.max + Vec3{4 * l0, 4 * l0, 4 * l0}};
    out.push_back(h);
  }
  {
    HardCase h{"gravity_100", "|g| = 100 m/s² (the edge of the advection net's training range)", base};
    h.scene.fluid = {block(0.f, side, 0.f, 1.f, 0.f, side)};
    h.scene.physics.gravity = {0.f, 0.f, -100.f};
    out.push_back(h);
  }
  {
    HardCase h{"gravity_200_viscosity_0.2", "|g| = 200 m/s² and ν = 0.2 m²/s, beyond the training range", base};
    h.scene.fluid = {block(0.f, side, 0.f, 1.f, 0.f, side)};
    h.scene.physics.gravity = {0.f, 0.f, -200.f};
    h.scene.physics.viscosity = 0.2f;
    out.push_back(h);
  }
  for (HardCase& h : out) h.scene.name = base.name + "_" + h.name;
  return out;
}

}  // namespace fgn
