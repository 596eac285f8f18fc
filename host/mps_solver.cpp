// The MPS step pipeline (DESIGN.md §3): one orchestrator for both backends. Every formula is an
// operation of detail/mps_ops.hpp run by detail::parallel_for; neighbour lists come from the grid
// search with the static boundary binned once (a scene with moving boundaries places and bins them
// again each step, after the advection: the walls are at t^{n+1} for every quantity at x*).
//
// Two neighbour searches per step, both at the Laplacian radius re_lap: one at xⁿ (viscosity), one
// at x* after advection (collision, number density, divergence, pressure equation, gradient). The
// quantities after the collision are evaluated at x** on the x* list with the actual distances: a
// pair can only be missed when the collision's displacement Δv·dt carries it across re_lap, where
// the weight w(r) = re/r − 1 is continuous and vanishes.
#include "fgn/mps.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "fgn/detail/conjugate_gradient.hpp"
#include "fgn/detail/mps_ops.hpp"
#include "fgn/detail/parallel.hpp"
#include "fgn/detail/particle_ops.hpp"
#include "fgn/detail/primitives.hpp"
#include "fgn/memory_estimate.hpp"
#include "fgn/neighbor_search.hpp"
#include "fluid_bookkeeping.hpp"
#include "moving_boundary.hpp"
#include "mps_ops_launchers.hpp"

FGN_DECLARE_CUDA_COUNT(fgn::detail::FlagCountOp)

namespace fgn {

namespace detail::mps {

Coefficients make_coefficients(const Scene& scene, const LatticeConstants& lattice) {
  const PhysicalParameters& phys = scene.physics;
  const MpsSettings& m = scene.solver.mps;
  const float l0 = phys.l0;
  const float d = 3.f;
  Coefficients c;
  c.dt = phys.dt;
  c.rho = phys.density;
  c.nu = phys.viscosity;
  c.g = phys.gravity;
  c.re_n = m.re_number_density * l0;
  c.re_lap = m.re_laplacian * l0;
  c.n0 = static_cast<float>(lattice.n0);
  c.lap_coef = static_cast<float>(2.0 * d / (lattice.lambda * lattice.n0_lap));
  c.grad_coef = static_cast<float>(d / lattice.n0);
  const float cd = m.collision_distance * l0;
  c.col_dist2 = cd * cd;
  c.col_factor = 0.5f * (1.f + m.restitution);
  c.beta = m.surface_beta;
  c.gamma = m.gamma;
  return c;
}

}  // namespace detail::mps

std::vector<std::string> mps_stage_names() {
  return {"neighbor_search", "viscosity", "collision", "density", "assemble", "pressure_solve", "correction",
          "bookkeeping"};
}

struct MpsSolver::Impl {
  Context& ctx;
  Scene scene;
  MpsSettings settings;
  LatticeConstants lattice;
  detail::mps::Coefficients c;
  Aabb domain;
  ParticleSet ps;
  CellGrid boundary_grid, fluid_grid;
  NeighborList list_n, list_star;
  Buffer<Vec3> accel, dv;
  Buffer<float> divergence;
  Buffer<std::uint8_t> unknown;
  Buffer<std::uint32_t> cols, row_len;
  Buffer<float> vals;
  Buffer<double> diag, rhs, solution;
  detail::ConjugateGradient cg;
  FluidBookkeeping book;
  MovingBoundary moving;
  std::int64_t steps = 0;
  MpsStepStats stats;
  MpsObserver* observer = nullptr;
  std::unique_ptr<StageTimer> timer;

  Impl(Context& context, const Scene& s, ParticleSet particles, const LatticeConstants& lat, const Aabb& dom,
       std::int64_t start_step, std::size_t removed)
      : ctx(context),
        scene(s),
        settings(s.solver.mps),
        lattice(lat),
        domain(dom),
        ps(std::move(particles)),
        boundary_grid(context.space()),
        fluid_grid(context.space()),
        list_n(context.space()),
        list_star(context.space()),
        accel(context.space()),
        dv(context.space()),
        divergence(context.space()),
        unknown(context.space()),
        cols(context.space()),
        row_len(context.space()),
        vals(context.space()),
        diag(context.space()),
        rhs(context.space()),
        solution(context.space()),
        cg(context.space()),
        book(context, ps),
        moving(context, s, ps),
        steps(start_step) {
    c = detail::mps::make_coefficients(scene, lattice);
    FGN_EXPECTS(settings.re_number_density <= settings.re_laplacian,
                "solver.mps.re_number_density must not exceed solver.mps.re_laplacian");
    book.set_removed(removed);
    book.set_sources(scene, start_step);
    book.set_container(scene);
    stats.step = steps;
    stats.removed = removed;

    const GridSpec spec = make_grid(domain.min, domain.max, c.re_lap);
    boundary_grid.set_spec(spec);
    fluid_grid.set_spec(spec);
    place_boundary(steps);
    stats.fluid = ps.fluid_count();
    ctx.synchronize();
  }

  // The boundary at step k's time (moving bodies placed there), binned.
  void place_boundary(std::int64_t k) {
    moving.place(ctx, ps, static_cast<double>(k) * c.dt);
    boundary_grid.bin_async(ctx, Span<const Vec3>(ps.position.data(), ps.boundary_count()), 0);
  }

  std::uint32_t nd() const { return static_cast<std::uint32_t>(ps.dummy_count()); }
  std::uint32_t nb() const { return static_cast<std::uint32_t>(ps.boundary_count()); }
  std::uint32_t nf() const { return static_cast<std::uint32_t>(ps.fluid_count()); }
  std::uint32_t nsolve() const { return static_cast<std::uint32_t>(ps.size() - ps.dummy_count()); }

  Span<const Vec3> fluid_positions() const { return {ps.position.data() + nb(), nf()}; }
  Span<const Vec3> solver_positions() const { return {ps.position.data() + nd(), nsolve()}; }

  void mark(int stage) {
    if (timer) timer->mark(stage);
  }

  detail::mps::NeighborRows rows_of(const NeighborList& l) const {
    return {l.offsets().data(), l.indices().data()};
  }

  void step() {
    if (timer) timer->begin_step();
    book.begin_step(steps, domain, fluid_grid);
    mark(mps_bookkeeping);

    const std::uint32_t n_fluid = nf(), n_solve = nsolve(), first_fluid = nb(), first_solve = nd();
    Vec3* x = ps.position.data();
    Vec3* u = ps.velocity.data();
    accel.resize(n_fluid);
    dv.resize(n_fluid);

    // Step 1: viscosity and gravity at xⁿ, then advection.
    fluid_grid.bin_async(ctx, fluid_positions(), first_fluid);
    find_neighbors(ctx, {fluid_positions(), first_fluid}, c.re_lap, {&boundary_grid, &fluid_grid}, list_n);
    mark(mps_neighbor_search);
    detail::parallel_for(ctx, n_fluid, detail::mps::ViscosityOp{c, x, u, rows_of(list_n), first_fluid, accel.data()});
    if (observer) observer->on_advection(steps, ps, Span<const Vec3>(accel.data(), n_fluid));
    detail::parallel_for(ctx, n_fluid, detail::mps::AdvectOp{c.dt, x, u, accel.data(), first_fluid});
    mark(mps_viscosity);
    if (moving.active()) {  // the walls to t^{n+1} for everything at x*
      place_boundary(steps + 1);
      mark(mps_bookkeeping);
    }

    // Step 2: neighbours at x*; collision (Jacobi).
    fluid_grid.bin_async(ctx, fluid_positions(), first_fluid);
    find_neighbors(ctx, {solver_positions(), first_solve}, c.re_lap, {&boundary_grid, &fluid_grid}, list_star);
    mark(mps_neighbor_search);
    const detail::mps::NeighborRows star = rows_of(list_star);
    const std::uint32_t fluid_row0 = first_fluid - first_solve;
    detail::parallel_for(ctx, n_fluid,
                         detail::mps::CollisionOp{c, x, u, ps.kind.data(), star, first_fluid, fluid_row0, dv.data()});
    if (observer) observer->on_collision(steps, ps, Span<const Vec3>(dv.data(), n_fluid));
    detail::parallel_for(ctx, n_fluid, detail::mps::ApplyCollisionOp{c.dt, x, u, dv.data(), first_fluid});
    mark(mps_collision);

    // Step 3: number density, free surface, divergence at x**.
    divergence.resize(n_solve);
    unknown.resize(n_solve);
    detail::parallel_for(ctx, n_solve,
                         detail::mps::DensityDivergenceOp{c, x, u, star, first_solve, ps.number_density.data(),
                                                          divergence.data(), unknown.data()});
    mark(mps_density);

    // Step 4: the pressure Poisson equation.
    const std::size_t entries = list_star.num_entries();
    cols.resize(std::max<std::size_t>(entries, 1));
    vals.resize(std::max<std::size_t>(entries, 1));
    row_len.resize(n_solve);
    diag.resize(n_solve);
    rhs.resize(n_solve);
    solution.resize(n_solve);
    const detail::mps::AssembleOp assemble{c,           x,           ps.kind.data(), ps.number_density.data(),
                                           divergence.data(), unknown.data(), star, first_solve,
                                           cols.data(), vals.data(), row_len.data(), diag.data(),
                                           rhs.data()};
    detail::mps::assemble_rows(ctx, n_solve, assemble);
    detail::parallel_for(ctx, n_solve,
                         detail::mps::InitialGuessOp{ps.pressure.data(), unknown.data(), first_solve,
                                                     settings.cg_warm_start, solution.data()});
    mark(mps_assemble);
    detail::SparseRowsView a{n_solve, star.offsets, row_len.data(), cols.data(), vals.data(), diag.data()};
    detail::CgSettings cgs;
    cgs.tolerance = settings.cg_tolerance;
    cgs.relative = settings.cg_relative;
    cgs.max_iterations = settings.cg_max_iterations;
    cgs.jacobi = settings.cg_jacobi;
    const detail::CgResult cgr = cg.solve(ctx, a, rhs.data(), solution.data(), cgs);
    mark(mps_pressure_solve);

    // Step 5: clamp, minimum-shifted gradient, correction.
    detail::parallel_for(ctx, n_solve,
                         detail::mps::ScatterPressureOp{solution.data(), unknown.data(), first_solve,
                                                        ps.pressure.data()});
    if (observer) observer->on_pressure(steps, ps, Span<const double>(solution.data(), n_solve));
    detail::parallel_for(ctx, n_fluid,
                         detail::mps::PressureGradientOp{c, x, ps.pressure.data(), star, first_fluid, fluid_row0,
                                                         accel.data()});
    detail::parallel_for(ctx, n_fluid, detail::mps::ApplyPressureOp{c.dt, x, u, accel.data(), first_fluid});
    mark(mps_correction);

    // Health: NaN or a runaway particle stops the run with the state of before this step.
    book.health_async();
    detail::parallel_count(ctx, n_solve, detail::FlagCountOp{unknown.data()}, book.extra_slot());
    std::uint32_t unknowns = 0;
    const float max_speed = book.read_health(&unknowns);
    mark(mps_bookkeeping);
    if (timer) timer->end_step();
    try {
      book.check(max_speed, scene.solver.max_speed, steps + 1, c.dt, "MPS");
    } catch (...) {
      if (moving.active()) place_boundary(steps);  // back with the restored fluid
      throw;
    }
    steps += 1;
    stats.step = steps;
    stats.cg_iterations = cgr.iterations;
    stats.cg_converged = cgr.converged;
    stats.cg_residual = cgr.residual_norm;
    stats.cg_relative_residual = cgr.relative_residual;
    stats.max_speed = max_speed;
    stats.unknowns = unknowns;
    stats.fluid = n_fluid;
    stats.removed = book.removed();
    stats.emitted = book.emitted();
    stats.drained = book.drained();
    stats.clamped = book.clamped_last();
    stats.contained = book.contained_last();
  }
};

MpsSolver::MpsSolver(Context& ctx, const Scene& scene, const HostParticles& initial) {
  require_device_memory(ctx, SolverKind::mps, scene, initial.counts(), 0);
  impl_ = std::make_unique<Impl>(ctx, scene, ParticleSet(initial, ctx.space()),
                                 initial_lattice_constants(initial, scene.physics.l0, scene.solver.mps.re_number_density,
                                                           scene.solver.mps.re_laplacian),
                                 scene_domain(scene, initial), 0, 0);
}

MpsSolver::MpsSolver(Context& ctx, const Scene& scene, const SolverState& state) {
  check_solver_state(state, "MPS solver state");
  require_device_memory(ctx, SolverKind::mps, scene, state.particles.counts(), state.step);
  impl_ = std::make_unique<Impl>(ctx, scene, particle_set_from(state, ctx.space()), state.lattice, state.domain,
                                 state.step, state.removed);
}

SolverState MpsSolver::state() const {
  return solver_state_of(impl_->ps, impl_->steps, impl_->book.removed(), impl_->lattice, impl_->domain);
}
MpsSolver::~MpsSolver() = default;

void MpsSolver::step() { impl_->step(); }
const ParticleSet& MpsSolver::particles() const { return impl_->ps; }
std::int64_t MpsSolver::steps_taken() const { return impl_->steps; }
double MpsSolver::time() const { return static_cast<double>(impl_->steps) * impl_->scene.physics.dt; }
const MpsStepStats& MpsSolver::last_stats() const { return impl_->stats; }
const LatticeConstants& MpsSolver::lattice() const { return impl_->lattice; }
const Aabb& MpsSolver::domain() const { return impl_->domain; }
Context& MpsSolver::context() const { return impl_->ctx; }
void MpsSolver::set_observer(MpsObserver* observer) { impl_->observer = observer; }
void MpsSolver::set_guard(bool on) { impl_->book.set_guard(on); }
void MpsSolver::enable_timing(bool on) {
  if (on && !impl_->timer) impl_->timer = std::make_unique<StageTimer>(impl_->ctx, mps_stage_names());
  if (!on) impl_->timer.reset();
}
const StageTimer* MpsSolver::timer() const { return impl_->timer.get(); }
void MpsSolver::reset_timing() {
  if (impl_->timer) impl_->timer->reset();
}

}  // namespace fgn
