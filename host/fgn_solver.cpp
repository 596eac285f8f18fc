// The FGN step pipeline (include/fgn/fgn_solver.hpp): one orchestrator for both backends, built from
// the graph builder, the feature operations, the networks and the MPS operators it shares with the
// classical solver (number density, pressure gradient, correction).
#include "fgn/fgn_solver.hpp"

#include <algorithm>
#include <cmath>

#include "fgn/detail/fgn_feature_ops.hpp"
#include "fgn/detail/fgn_step_ops.hpp"
#include "fgn/detail/mps_ops.hpp"
#include "fgn/detail/parallel.hpp"
#include "fgn/error.hpp"
#include "fgn/fgn_graphs.hpp"
#include "fgn/memory_estimate.hpp"
#include "fgn/neighbor_search.hpp"
#include "fgn/nn/fused.hpp"
#include "fgn/nn/networks.hpp"
#include "fluid_bookkeeping.hpp"
#include "moving_boundary.hpp"
#include "mps_ops_launchers.hpp"

FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::features::AdvectionFeaturesOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::features::CollisionFeaturesOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::features::PressureFeaturesOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::features::WeightSumOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::fgn_step::AdvectOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::fgn_step::CollideOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::fgn_step::ScatterPressureOp)

namespace fgn {

namespace ft = detail::features;

std::vector<std::string> fgn_stage_names() {
  return {"graph1", "advection_net", "collision_net", "number_density", "graph2", "pressure_net", "correction",
          "bookkeeping"};
}

namespace {
// One network with its parameters on the device and its scratch.
struct NetRun {
  nn::NetModel model;
  nn::Network<float> net;
  Buffer<float> params;
  nn::NetworkCache<float> cache;
  nn::Matrix<float> features, out;
  ft::Standardizer in, outs;
  Buffer<float> scratch;  // the fused kernels' embeddings
  bool fused = false;     // node network on the GPU through nn::fused_node_forward
  NetRun(const nn::NetModel& m, MemorySpace s)
      : model(m), net(m.config, s), params(s), cache(s), features(s), out(s),
        in(ft::make_standardizer(m.input_mean, m.input_std)), outs(ft::make_standardizer(m.output_mean, m.output_std)),
        scratch(s) {
    params.copy_from_host(m.parameters.data(), m.parameters.size());
  }
  void run(Context& ctx, const NodeGraph& g, std::uint32_t output_rows) {
    nn::GraphBatch<float> b;
    b.graph = g.view();
    b.edge_weight = g.weight.data();
    b.features = features.view();
    b.output_rows = output_rows;
    if (fused) {
      nn::fused_node_forward(ctx, model.config, net.layout(), params.data(), b, out, scratch);
      return;
    }
    net.infer(ctx, params.data(), b, out, cache);
  }
};

// Whether both node networks have fused kernels (the fused inference's memory estimate assumes both).
bool can_fuse(const nn::FgnModel& model) {
  return nn::fused_inference_supported(model.net(nn::NetRole::advection).config) &&
         nn::fused_inference_supported(model.net(nn::NetRole::pressure).config);
}
}  // namespace

struct FgnSolver::Impl {
  Context& ctx;
  Scene scene;
  LatticeConstants lattice;
  detail::mps::Coefficients c;
  Aabb domain;
  ParticleSet ps;
  NetRun adv, col, prs;
  float r_adv, r_col, r_prs;
  float model_dt;  // the time step of the model's training data (the pressure net's div_dt feature)
  GraphBuilder builder;
  NodeGraph graph1, pairs, graph2;
  CellGrid boundary_grid, fluid_grid;  // the number-density search (2.1 l0)
  NeighborList list_n;
  Buffer<Vec3> accel, dv;
  Buffer<float> divergence;
  Buffer<float> weight_sum;  // per graph-2 node, for a pressure net that reads it
  Buffer<std::uint8_t> carry;
  FluidBookkeeping book;
  MovingBoundary moving;
  std::unique_ptr<BoundaryBodies> bodies;  // the scene's, for a share of its moving boundary
  std::int64_t clock = 0;                  // the run's step at this solver's step 0
  bool fused_for_memory = false;           // the fused inference, because layer by layer does not fit
  std::int64_t steps = 0;
  FgnStepStats stats;
  std::unique_ptr<StageTimer> timer;

  Impl(Context& context, const Scene& s, ParticleSet particles, const nn::FgnModel& model,
       const LatticeConstants& lat, const Aabb& dom, std::int64_t start_step, std::size_t removed,
       bool fused_only_fits, const BoundaryShare* share = nullptr)
      : ctx(context),
        scene(s),
        lattice(lat),
        c(detail::mps::make_coefficients(s, lattice)),
        domain(dom),
        ps(std::move(particles)),
        adv(model.net(nn::NetRole::advection), context.space()),
        col(model.net(nn::NetRole::collision), context.space()),
        prs(model.net(nn::NetRole::pressure), context.space()),
        r_adv(adv.model.cutoff_l0 * s.physics.l0),
        r_col(col.model.cutoff_l0 * s.physics.l0),
        r_prs(prs.model.cutoff_l0 * s.physics.l0),
        model_dt(model.dt),
        builder(context, make_grid(domain.min, domain.max, std::max({r_adv, r_prs, c.re_n}))),
        graph1(context.space()),
        pairs(context.space()),
        graph2(context.space()),
        boundary_grid(context.space(), make_grid(domain.min, domain.max, c.re_n)),
        fluid_grid(context.space(), boundary_grid.spec()),
        list_n(context.space()),
        accel(context.space()),
        dv(context.space()),
        divergence(context.space()),
        weight_sum(context.space()),
        carry(context.space()),
        book(context, ps),
        moving(share ? MovingBoundary(context) : MovingBoundary(context, s, ps)),
        fused_for_memory(fused_only_fits),
        steps(start_step) {
    // Inference needs the graphs' transposes only for GCN's message function.
    graph1.with_transpose = nn::forward_needs_transpose(adv.model.config);
    pairs.with_transpose = nn::forward_needs_transpose(col.model.config);
    graph2.with_transpose = nn::forward_needs_transpose(prs.model.config);
    if (fused_for_memory) use_fused(true);
    if (share) share_boundary(*share);
    book.set_removed(removed);
    book.set_sources(scene, start_step);
    if (!share) book.set_container(scene);  // a rank's share: the distributed solver keeps the walls
    stats.step = steps;
    stats.removed = removed;
    place_boundary(steps);
    stats.fluid = ps.fluid_count();
    ctx.synchronize();
  }

  // The particles' boundary is `share` of the scene's (MovingBoundary for those particles).
  void share_boundary(const BoundaryShare& share) {
    FGN_EXPECTS(share.ids.size() == ps.boundary_count(), "FgnSolver: a boundary share of ", share.ids.size(),
                " particles for ", ps.boundary_count(), " boundary particles");
    clock = share.clock_step;
    if (!has_moving_boundaries(scene)) return;
    if (!bodies) bodies = std::make_unique<BoundaryBodies>(build_boundary_bodies(scene));
    moving = MovingBoundary(ctx, scene, *bodies, share.ids);
  }

  // The boundary at step k's time (moving bodies placed there), binned for both searches.
  void place_boundary(std::int64_t k) {
    moving.place(ctx, ps, static_cast<double>(k + clock) * scene.physics.dt);
    const Span<const Vec3> boundary(ps.position.data(), ps.boundary_count());
    builder.set_boundary(ctx, boundary);
    boundary_grid.bin_async(ctx, boundary, 0);
  }

  // The node networks on the fused GPU kernels where their configuration has them (the CPU: never).
  void use_fused(bool on) {
    for (NetRun* r : {&adv, &prs}) r->fused = on && ctx.is_cuda() && nn::fused_inference_supported(r->model.config);
  }

  void mark(int stage) {
    if (timer) timer->mark(stage);
  }

  void step() {
    if (timer) timer->begin_step();
    book.begin_step(steps, domain, fluid_grid);
    mark(fgn_bookkeeping);
    const auto nd = static_cast<std::uint32_t>(ps.dummy_count()), nb = static_cast<std::uint32_t>(ps.boundary_count());
    const auto nf = static_cast<std::uint32_t>(ps.fluid_count()), n = static_cast<std::uint32_t>(ps.size());
    Vec3* x = ps.position.data();
    Vec3* v = ps.velocity.data();
    const float dt = scene.physics.dt;
    accel.resize(nf);
    dv.resize(nf);

    // Graph 1 on xⁿ; advection net (eqs. 18–20).
    builder.build_advection(ctx, Span<const Vec3>(x, n), nb, r_adv, graph1);
    mark(fgn_graph1);
    adv.features.resize(graph1.num_nodes, 8);
    const float log_nu = std::log10(std::max(scene.physics.viscosity, 1e-12f));
    detail::parallel_for(ctx, graph1.num_nodes,
                         ft::AdvectionFeaturesOp{graph1.node_particle.data(), v, ps.kind.data(), scene.physics.gravity,
                                                 log_nu, adv.in, adv.features.data()});
    adv.run(ctx, graph1, nf);
    detail::parallel_for(ctx, nf,
                         detail::fgn_step::AdvectOp{adv.out.data(), adv.outs, scene.physics.gravity, scene.physics.viscosity, dt, nb, x, v,
                                                    accel.data()});
    mark(fgn_advection);
    if (moving.active()) {  // the walls to t^{n+1} for the collision pairs at x* and everything after
      place_boundary(steps + 1);
      mark(fgn_bookkeeping);
    }

    // Collision net on graph 1's close pairs at x* (eqs. 21–23); skipped when there are none.
    builder.build_collision(ctx, graph1, Span<const Vec3>(x, n), Span<const ParticleKind>(ps.kind.data(), n), r_col,
                            pairs);
    stats.collision_pairs = pairs.num_edges;
    if (pairs.num_edges > 0) {
      col.features.resize(pairs.num_edges, 6);
      detail::parallel_for(ctx, pairs.num_edges,
                           ft::CollisionFeaturesOp{pairs.src.data(), pairs.dst.data(), pairs.node_particle.data(), x, v,
                                                   col.in, col.features.data()});
      col.run(ctx, pairs, pairs.num_nodes);
      detail::parallel_for(ctx, nf, detail::fgn_step::CollideOp{col.out.data(), col.outs, dt, nb, x, v, dv.data()});
    }
    mark(fgn_collision);

    // Number density at x** (the MPS formula, at re_n) and the particles carrying pressure.
    const std::uint32_t n_solve = n - nd;
    const Span<const Vec3> solver_x(x + nd, n_solve);
    fluid_grid.bin_async(ctx, Span<const Vec3>(x + nb, nf), nb);
    find_neighbors(ctx, {solver_x, nd}, c.re_n, {&boundary_grid, &fluid_grid}, list_n);
    const detail::mps::NeighborRows rows{list_n.offsets().data(), list_n.indices().data()};
    divergence.resize(n_solve);
    carry.resize(n_solve);
    detail::parallel_for(ctx, n_solve,
                         detail::mps::DensityDivergenceOp{c, x, v, rows, nd, ps.number_density.data(),
                                                          divergence.data(), carry.data()});
    mark(fgn_density);

    // Graph 2 and the pressure net (eq. 24). At a radius within the number density's (the paper's
    // 1.705 l0 against 2.1 l0) its pairs are those of the density's list, at the same positions.
    const Span<const std::uint8_t> carried(carry.data(), n_solve);
    if (r_prs <= c.re_n)
      builder.build_pressure(ctx, solver_x, carried, r_prs, list_n, nd, graph2);
    else
      builder.build_pressure(ctx, solver_x, carried, r_prs, graph2);
    stats.pressure_nodes = graph2.num_nodes;
    mark(fgn_graph2);
    ps.pressure.fill_zero(ctx.stream());
    if (graph2.num_nodes > 0) {
      prs.features.resize(graph2.num_nodes, prs.model.inputs.size());
      const bool reads_weight_sum = nn::reads_weight_sum(prs.model);
      if (reads_weight_sum) {
        weight_sum.resize(graph2.num_nodes);
        detail::parallel_for(ctx, graph2.num_nodes,
                             ft::WeightSumOp{graph2.offsets.data(), graph2.weight.data(), weight_sum.data()});
      }
      detail::parallel_for(ctx, graph2.num_nodes,
                           ft::PressureFeaturesOp{graph2.node_particle.data(), v + nd, ps.number_density.data() + nd,
                                                  ps.kind.data() + nd, nn::reads_divergence(prs.model) ? divergence.data() : nullptr,
                                                  1.f / c.n0, model_dt, prs.in, prs.features.data(),
                                                  reads_weight_sum ? weight_sum.data() : nullptr});
      prs.run(ctx, graph2, graph2.num_nodes);
      detail::parallel_for(ctx, graph2.num_nodes,
                           detail::fgn_step::ScatterPressureOp{prs.out.data(), graph2.node_particle.data(), prs.outs,
                                                               model_dt == dt ? 1.f : model_dt / dt, nd,
                                                               ps.pressure.data()});
    }
    mark(fgn_pressure);

    // The MPS pressure gradient and the final update (eqs. 25–26).
    detail::parallel_for(ctx, nf,
                         detail::mps::PressureGradientOp{c, x, ps.pressure.data(), rows, nb, nb - nd, accel.data()});
    detail::parallel_for(ctx, nf, detail::mps::ApplyPressureOp{dt, x, v, accel.data(), nb});
    mark(fgn_correction);

    book.health_async();
    const float max_speed = book.read_health();
    mark(fgn_bookkeeping);
    if (timer) timer->end_step();
    try {
      book.check(max_speed, scene.solver.max_speed, steps + 1, dt, "FGN");
    } catch (...) {
      if (moving.active()) place_boundary(steps);  // back with the restored fluid
      throw;
    }
    steps += 1;
    stats.step = steps;
    stats.max_speed = max_speed;
    stats.fluid = nf;
    stats.removed = book.removed();
    stats.emitted = book.emitted();
    stats.drained = book.drained();
    stats.clamped = book.clamped_last();
    stats.contained = book.contained_last();
  }
};

FgnSolver::FgnSolver(Context& ctx, const Scene& scene, const HostParticles& initial, const nn::FgnModel& model,
                     const std::string& model_path, const LatticeConstants* lattice, const BoundaryShare* share) {
  nn::check_model_for_scene(model, model_path, scene);
  const bool fused = fgn_needs_fused_inference(ctx, scene, initial.counts(), 0, can_fuse(model));
  impl_ = std::make_unique<Impl>(ctx, scene, ParticleSet(initial, ctx.space()), model,
                                 lattice ? *lattice
                                         : initial_lattice_constants(initial, scene.physics.l0,
                                                                     scene.solver.mps.re_number_density,
                                                                     scene.solver.mps.re_laplacian),
                                 scene_domain(scene, initial), 0, 0, fused, share);
}

FgnSolver::FgnSolver(Context& ctx, const Scene& scene, const SolverState& state, const nn::FgnModel& model,
                     const std::string& model_path) {
  nn::check_model_for_scene(model, model_path, scene);
  check_solver_state(state, "FGN solver state");
  const bool fused = fgn_needs_fused_inference(ctx, scene, state.particles.counts(), state.step, can_fuse(model));
  impl_ = std::make_unique<Impl>(ctx, scene, particle_set_from(state, ctx.space()), model, state.lattice,
                                 state.domain, state.step, state.removed, fused);
}

SolverState FgnSolver::state() const {
  return solver_state_of(impl_->ps, impl_->steps, impl_->book.removed(), impl_->lattice, impl_->domain);
}
FgnSolver::~FgnSolver() = default;

void FgnSolver::step() { impl_->step(); }
void FgnSolver::reset_particles(const HostParticles& particles, std::int64_t steps_taken, const BoundaryShare* share) {
  Impl& m = *impl_;
  FGN_EXPECTS(m.scene.emitters.empty() && m.scene.sinks.empty() && (share || !m.moving.active()),
              "FgnSolver::reset_particles: not for scenes with emitters or sinks, nor with moving boundaries without "
              "a boundary share");
  m.ps = ParticleSet(particles, m.ctx.space());  // the bookkeeping refers to this object
  if (share) m.share_boundary(*share);
  m.steps = steps_taken;
  m.stats.step = steps_taken;
  m.stats.fluid = m.ps.fluid_count();
  m.place_boundary(m.steps);
  m.ctx.synchronize();
}
const ParticleSet& FgnSolver::particles() const { return impl_->ps; }
std::int64_t FgnSolver::steps_taken() const { return impl_->steps; }
double FgnSolver::time() const { return static_cast<double>(impl_->steps) * impl_->scene.physics.dt; }
const FgnStepStats& FgnSolver::last_stats() const { return impl_->stats; }
const LatticeConstants& FgnSolver::lattice() const { return impl_->lattice; }
const Aabb& FgnSolver::domain() const { return impl_->domain; }
void FgnSolver::enable_timing(bool on) {
  if (on && !impl_->timer) impl_->timer = std::make_unique<StageTimer>(impl_->ctx, fgn_stage_names());
  if (!on) impl_->timer.reset();
}
const StageTimer* FgnSolver::timer() const { return impl_->timer.get(); }
void FgnSolver::set_guard(bool on) { impl_->book.set_guard(on); }
void FgnSolver::set_fused_inference(bool on) {
  if (!on && impl_->fused_for_memory)
    throw OutOfDeviceMemory(detail::concat(impl_->scene.origin(),
                                           ": the FGN solver's layer-by-layer inference does not fit the GPU's free "
                                           "memory; it runs the fused inference"));
  impl_->use_fused(on);
}
bool FgnSolver::fused_inference() const { return impl_->adv.fused || impl_->prs.fused; }
bool FgnSolver::fused_for_memory() const { return impl_->fused_for_memory; }
void FgnSolver::reset_timing() {
  if (impl_->timer) impl_->timer->reset();
}

}  // namespace fgn
