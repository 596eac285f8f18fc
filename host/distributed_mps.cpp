// The MPS step over MPI ranks (include/fgn/distributed_mps.hpp): the operations of
// detail/mps_ops.hpp on each rank's owned and ghost particles, and the conjugate-gradient recurrence
// of host/conjugate_gradient.cpp over the ranks' owned rows (detail/distributed_ops.hpp), on the
// backend of the run. The particles travel between ranks through host memory; on the GPU each step
// uploads the rank's particles once and downloads its own once, and every CG iteration moves only
// the halo entries and three dot products through the host.
#include "fgn/distributed_mps.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <unordered_map>

#include "fgn/context.hpp"
#include "fgn/detail/conjugate_gradient.hpp"
#include "fgn/detail/distributed_ops.hpp"
#include "fgn/detail/mps_ops.hpp"
#include "fgn/detail/parallel.hpp"
#include "fgn/detail/particle_ops.hpp"
#include "fgn/error.hpp"
#include "fgn/neighbor_search.hpp"
#include "distributed_share.hpp"
#include "mps_ops_launchers.hpp"

FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::distributed::SpmvRowsOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::distributed::CgStartRowsOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::distributed::CgStartSumsRowsOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::distributed::CgUpdateRowsOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::distributed::ResidualRowsOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::distributed::GatherRowsOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::distributed::ScatterRowsOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::distributed::PressureToDoubleOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::distributed::PressureFromDoubleRowsOp)


namespace fgn {
namespace {

// Values of the rows this rank holds but does not own, from the ranks that own them, in the
// context's memory space (staged through the host).
struct Halo {
  std::vector<std::vector<std::uint32_t>> send_rows;  // per rank: my owned rows it wants, in its order
  std::vector<std::vector<std::uint32_t>> recv_rows;  // per rank: my rows it owns, in the same order
  Buffer<std::uint32_t> send_all{MemorySpace::host}, recv_all{MemorySpace::host};  // concatenated, by rank
  mutable Buffer<double> send_values{MemorySpace::host}, recv_values{MemorySpace::host};
  mutable std::vector<double> staging;

  // After send_rows and recv_rows are set: their device copies.
  void upload(Context& ctx) {
    std::vector<std::uint32_t> all;
    for (const auto& r : send_rows) all.insert(all.end(), r.begin(), r.end());
    send_all = Buffer<std::uint32_t>(ctx.space());
    send_all.copy_from_host(all.data(), all.size(), ctx.stream());
    send_values = Buffer<double>(all.size(), ctx.space());
    all.clear();
    for (const auto& r : recv_rows) all.insert(all.end(), r.begin(), r.end());
    recv_all = Buffer<std::uint32_t>(ctx.space());
    recv_all.copy_from_host(all.data(), all.size(), ctx.stream());
    recv_values = Buffer<double>(all.size(), ctx.space());
    ctx.synchronize();  // `all` goes out of scope
  }

  void exchange(Context& ctx, const dist::Communicator& comm, double* v) const {
    namespace dd = detail::distributed;
    detail::parallel_for(ctx, send_all.size(), dd::GatherRowsOp{send_all.data(), v, send_values.data()});
    staging.resize(std::max(send_values.size(), recv_values.size()));
    send_values.copy_to_host(staging.data(), ctx.stream());
    ctx.synchronize();
    std::vector<std::vector<std::uint8_t>> send(send_rows.size());
    std::size_t at = 0;
    for (std::size_t s = 0; s < send_rows.size(); ++s) {
      send[s].resize(send_rows[s].size() * sizeof(double));
      if (!send[s].empty()) std::memcpy(send[s].data(), staging.data() + at, send[s].size());
      at += send_rows[s].size();
    }
    const auto got = comm.exchange(send);
    at = 0;
    for (std::size_t s = 0; s < recv_rows.size(); ++s) {
      FGN_EXPECTS(got[s].size() == recv_rows[s].size() * sizeof(double), "distributed MPS: rank ", s, " sent ",
                  got[s].size() / sizeof(double), " halo values, expected ", recv_rows[s].size());
      if (!got[s].empty()) std::memcpy(staging.data() + at, got[s].data(), got[s].size());
      at += recv_rows[s].size();
    }
    if (at > 0)
      detail::copy_bytes(recv_values.data(), recv_values.space(), staging.data(), MemorySpace::host,
                         at * sizeof(double), ctx.stream());
    detail::parallel_for(ctx, recv_all.size(), dd::ScatterRowsOp{recv_all.data(), recv_values.data(), v});
  }
};

std::vector<std::uint8_t> bytes_of(const std::vector<std::uint32_t>& v) {
  std::vector<std::uint8_t> b(v.size() * sizeof(std::uint32_t));
  if (!v.empty()) std::memcpy(b.data(), v.data(), b.size());
  return b;
}

}  // namespace

struct DistributedMpsSolver::Impl {
  dist::Communicator comm;
  Scene scene;
  MpsSettings settings;
  LatticeConstants lattice;
  detail::mps::Coefficients c;
  Aabb domain;
  int rebalance_every;
  std::unique_ptr<RankShare> share;
  Context ctx;                 // the step's backend
  Context host{Backend::cpu};  // the whole boundary's placement (RankShare::boundary_all is on the host)
  std::unique_ptr<MovingBoundary> moving;
  CellGrid boundary_grid, fluid_grid;
  NeighborList list_n, list_star;
  // The rank's particles for the step (boundary, own fluid, ghosts): staged on the host, worked on
  // in the context's memory space.
  std::vector<Vec3> hx, hu;
  std::vector<ParticleKind> hkind;
  std::vector<float> hp, hnden;
  std::vector<std::uint32_t> hid;
  Buffer<Vec3> x, u, accel, dv;
  Buffer<ParticleKind> kind;
  Buffer<float> p, nden, divergence, vals;
  Buffer<std::uint32_t> cols, row_len, owned_rows_d;
  Buffer<std::uint8_t> unknown;
  Buffer<double> diag, rhs, solution, pd;
  // The CG's vectors and the rows' shares of its dot products.
  Buffer<double> r, uu, w, m, nn, z, q, sv, pp, dinv;
  Buffer<detail::CgSums> terms;
  std::int64_t steps = 0;
  std::unique_ptr<DistributedBookkeeping> book;
  DistributedMpsStats stats;

  Impl(const dist::Communicator& cm, const Scene& s, Backend backend, int axis, int every, const SolverState* saved)
      : comm(cm),
        scene(s),
        settings(s.solver.mps),
        rebalance_every(every),
        ctx(backend),
        boundary_grid(ctx.space()),
        fluid_grid(ctx.space()),
        list_n(ctx.space()),
        list_star(ctx.space()),
        x(ctx.space()),
        u(ctx.space()),
        accel(ctx.space()),
        dv(ctx.space()),
        kind(ctx.space()),
        p(ctx.space()),
        nden(ctx.space()),
        divergence(ctx.space()),
        vals(ctx.space()),
        cols(ctx.space()),
        row_len(ctx.space()),
        owned_rows_d(ctx.space()),
        unknown(ctx.space()),
        diag(ctx.space()),
        rhs(ctx.space()),
        solution(ctx.space()),
        pd(ctx.space()),
        r(ctx.space()),
        uu(ctx.space()),
        w(ctx.space()),
        m(ctx.space()),
        nn(ctx.space()),
        z(ctx.space()),
        q(ctx.space()),
        sv(ctx.space()),
        pp(ctx.space()),
        dinv(ctx.space()),
        terms(ctx.space()) {
    const float width = distributed_ghost_width_l0 * s.physics.l0;
    if (saved) {
      lattice = saved->lattice;
      domain = saved->domain;
      steps = saved->step;
      share = std::make_unique<RankShare>(comm, *saved, axis, width);
      book = std::make_unique<DistributedBookkeeping>(s, steps, saved->removed, nullptr);
    } else {
      const HostParticles initial = build_particles(s);
      lattice = initial_lattice_constants(initial, s.physics.l0, settings.re_number_density, settings.re_laplacian);
      domain = scene_domain(s, initial);
      share = std::make_unique<RankShare>(comm, initial, axis, width);
      book = std::make_unique<DistributedBookkeeping>(s, 0, 0, &initial);
    }
    c = detail::mps::make_coefficients(s, lattice);
    moving = std::make_unique<MovingBoundary>(host, s, share->boundary_all.size());
    const GridSpec spec = make_grid(domain.min, domain.max, c.re_lap);
    boundary_grid.set_spec(spec);
    fluid_grid.set_spec(spec);
    place_boundary(steps);
    book->count(stats, *share, steps, StepHealth{});
  }

  // The boundary at step k's time (moving bodies placed there; every rank its share).
  void place_boundary(std::int64_t k) { share->place_boundary(host, *moving, static_cast<double>(k) * c.dt); }

  // The halo of the solver rows [0, ns) whose particles this rank holds but does not own (walls by
  // their position at x**, ghosts by their sender).
  Halo build_halo(std::uint32_t nb, std::uint32_t nf_own, const std::vector<int>& source,
                  std::vector<std::uint32_t>& owned_rows) const {
    const std::uint32_t nd_local = share->nd_local;
    const dist::SlabDecomposition& slabs = share->slabs;
    const auto ranks = static_cast<std::size_t>(comm.size());
    Halo h;
    h.send_rows.resize(ranks);
    h.recv_rows.resize(ranks);
    std::vector<std::vector<std::uint32_t>> want(ranks);
    std::unordered_map<std::uint32_t, std::uint32_t> row_of_id;
    owned_rows.clear();
    const std::uint32_t n = static_cast<std::uint32_t>(hx.size());
    for (std::uint32_t i = nd_local; i < n; ++i) {
      const std::uint32_t row = i - nd_local;
      int owner;
      if (i < nb) owner = slabs.owner(hx[i]);                              // walls: by position
      else if (i < nb + nf_own) owner = comm.rank();                       // owned fluid
      else owner = source[i - nb - nf_own];                                // ghost fluid: its sender
      if (owner == comm.rank()) {
        owned_rows.push_back(row);
        row_of_id.emplace(hid[i], row);
      } else {
        want[static_cast<std::size_t>(owner)].push_back(hid[i]);
        h.recv_rows[static_cast<std::size_t>(owner)].push_back(row);
      }
    }
    std::vector<std::vector<std::uint8_t>> send(ranks);
    for (std::size_t k = 0; k < ranks; ++k) send[k] = bytes_of(want[k]);
    const auto asked = comm.exchange(send);
    for (std::size_t k = 0; k < ranks; ++k) {
      const std::size_t count = asked[k].size() / sizeof(std::uint32_t);
      for (std::size_t j = 0; j < count; ++j) {
        std::uint32_t wanted;
        std::memcpy(&wanted, asked[k].data() + j * sizeof(std::uint32_t), sizeof wanted);
        const auto it = row_of_id.find(wanted);
        FGN_EXPECTS(it != row_of_id.end(), "distributed MPS: rank ", k, " asked rank ", comm.rank(), " for particle ",
                    wanted, ", which it does not own");
        h.send_rows[k].push_back(it->second);
      }
    }
    return h;
  }

  // MpsSolver's recurrence (host/conjugate_gradient.cpp) on the owned rows (`rows`, nr of them, in
  // the context's memory space); the other rows' entries of x, u and m come from their owners before
  // each product, and the dot products are summed over the ranks.
  detail::CgResult solve(const detail::SparseRowsView& a, const std::uint32_t* rows, std::uint32_t nr,
                         const Halo& halo, double* xs) {
    namespace dd = detail::distributed;
    const std::size_t ns = a.rows;
    for (Buffer<double>* v : {&r, &uu, &w, &m, &nn, &z, &q, &sv, &pp, &dinv}) {
      v->resize(ns);
      v->fill_zero(ctx.stream());
    }
    terms.resize(nr);
    const detail::CgVectors v{r.data(), uu.data(), w.data(), m.data(), nn.data(), z.data(), q.data(), sv.data(),
                              pp.data(), dinv.data(), nullptr, nullptr, nullptr, nullptr};
    const auto spmv = [&](double* in, double* out) {
      halo.exchange(ctx, comm, in);
      detail::parallel_for(ctx, nr, dd::SpmvRowsOp{a, rows, in, out});
    };
    const auto sums = [&] { return detail::sum_terms(ctx, terms.data(), nr); };
    const double* b = rhs.data();
    spmv(xs, nn.data());
    detail::parallel_for(ctx, nr, dd::CgStartRowsOp{v, a, rows, b, settings.cg_jacobi, terms.data()});
    const double bb = comm.sum(sums().gamma);
    spmv(uu.data(), w.data());
    detail::parallel_for(ctx, nr, dd::CgStartSumsRowsOp{v, rows, terms.data()});
    const detail::CgSums t = sums();
    std::vector<detail::CgScalars> sc(static_cast<std::size_t>(settings.cg_max_iterations) + 2);
    sc[0] = {comm.sum(t.gamma), comm.sum(t.delta), comm.sum(t.rho), 0.0};
    const double tol2 = settings.cg_tolerance * settings.cg_tolerance;
    const double threshold2 = settings.cg_relative ? tol2 * bb : tol2;
    int done = 0;
    const int it = detail::cg_iterate(
        sc.data(), threshold2, settings.cg_max_iterations, [&] { spmv(m.data(), nn.data()); },
        [&](double alpha, double beta) {
          detail::parallel_for(ctx, nr, dd::CgUpdateRowsOp{v, rows, alpha, beta, xs, terms.data()});
          const detail::CgSums local = sums();
          return detail::CgSums{comm.sum(local.gamma), comm.sum(local.delta), comm.sum(local.rho), 0.0};
        },
        done);
    spmv(xs, nn.data());
    detail::parallel_for(ctx, nr, dd::ResidualRowsOp{rows, b, nn.data(), terms.data()});
    const double res2 = sums().gamma;
    detail::CgResult out;
    out.iterations = it;
    out.converged = done == 1;
    out.b_norm = std::sqrt(bb);
    out.residual_norm = std::sqrt(comm.sum(res2));
    out.relative_residual = out.b_norm > 0 ? out.residual_norm / out.b_norm : 0.0;
    return out;
  }

  template <class T>
  void upload(Buffer<T>& d, const std::vector<T>& h) {
    d.copy_from_host(h.data(), h.size(), ctx.stream());
  }

  void step() {
    namespace dd = detail::distributed;
    book->remove_due(*share, steps, domain);
    const bool rebalanced = share->rebalance_when_due(steps, rebalance_every);
    if (!rebalanced && moving->active())
      share->select_boundary();  // the walls, at t^n since the last step, have moved: this rank's again
    const bool rebin = rebalanced || moving->active() || !boundary_grid.is_binned();
    book->emit_due(*share, steps);
    std::vector<dist::Particle>& owned = share->owned;
    const std::vector<std::uint32_t>& boundary_local = share->boundary_local;
    const HostParticles& boundary_all = share->boundary_all;
    std::vector<float>& boundary_pressure = share->boundary_pressure;
    const std::vector<dist::Particle> before = owned;
    std::vector<int> source;
    const std::vector<dist::Particle> ghosts =
        dist::gather_ghosts(comm, share->slabs, owned, share->ghost_width, &source);

    // Local particles: this rank's boundary (dummy, wall), its fluid, the ghosts.
    const auto nb = static_cast<std::uint32_t>(boundary_local.size());
    const auto nf_own = static_cast<std::uint32_t>(owned.size());
    const auto nf = static_cast<std::uint32_t>(owned.size() + ghosts.size());
    const std::uint32_t n = nb + nf, nd = share->nd_local, n_solve = n - nd;
    hx.resize(n);
    hu.resize(n);
    hkind.resize(n);
    hp.resize(n);
    hnden.resize(n);
    hid.resize(n);
    for (std::uint32_t k = 0; k < nb; ++k) {
      const std::uint32_t i = boundary_local[k];
      hx[k] = boundary_all.position[i];
      hu[k] = boundary_all.velocity[i];
      hkind[k] = boundary_all.kind[i];
      hp[k] = boundary_pressure[k];
      hnden[k] = 0.f;
      hid[k] = i;
    }
    for (std::uint32_t k = 0; k < nf; ++k) {
      const dist::Particle& g = k < nf_own ? owned[k] : ghosts[k - nf_own];
      hx[nb + k] = g.x;
      hu[nb + k] = g.u;
      hkind[nb + k] = ParticleKind::fluid;
      hp[nb + k] = g.pressure;
      hnden[nb + k] = g.number_density;
      hid[nb + k] = g.id;
    }
    upload(x, hx);
    upload(u, hu);
    upload(kind, hkind);
    upload(p, hp);
    upload(nden, hnden);
    accel.resize(nf);
    dv.resize(nf);
    if (rebin) {  // a static boundary is binned once per share (the grid keeps its own sorted copy)
      boundary_grid.bin_async(ctx, {x.data(), nb}, 0);
    }

    // Step 1: viscosity at xⁿ, advection (owned and ghost fluid alike).
    const Span<const Vec3> fluid_x(x.data() + nb, nf);
    fluid_grid.bin_async(ctx, fluid_x, nb);
    find_neighbors(ctx, {fluid_x, nb}, c.re_lap, {&boundary_grid, &fluid_grid}, list_n);
    const detail::mps::NeighborRows rows_n{list_n.offsets().data(), list_n.indices().data()};
    detail::parallel_for(ctx, nf, detail::mps::ViscosityOp{c, x.data(), u.data(), rows_n, nb, accel.data()});
    detail::parallel_for(ctx, nf, detail::mps::AdvectOp{c.dt, x.data(), u.data(), accel.data(), nb});
    if (moving->active()) {  // the walls to t^{n+1} for everything at x* (this step's share of them)
      moving->place(host, share->boundary_all.position.data(), share->boundary_all.velocity.data(),
                    static_cast<double>(steps + 1) * c.dt);
      for (std::uint32_t k = 0; k < nb; ++k) {
        hx[k] = boundary_all.position[boundary_local[k]];
        hu[k] = boundary_all.velocity[boundary_local[k]];
      }
      detail::copy_bytes(x.data(), x.space(), hx.data(), MemorySpace::host, nb * sizeof(Vec3), ctx.stream());
      detail::copy_bytes(u.data(), u.space(), hu.data(), MemorySpace::host, nb * sizeof(Vec3), ctx.stream());
      boundary_grid.bin_async(ctx, {x.data(), nb}, 0);
    }

    // Step 2: neighbours at x*, collision.
    fluid_grid.bin_async(ctx, fluid_x, nb);
    find_neighbors(ctx, {Span<const Vec3>(x.data() + nd, n_solve), nd}, c.re_lap, {&boundary_grid, &fluid_grid},
                   list_star);
    const detail::mps::NeighborRows star{list_star.offsets().data(), list_star.indices().data()};
    const std::uint32_t fluid_row0 = nb - nd;
    detail::parallel_for(ctx, nf,
                         detail::mps::CollisionOp{c, x.data(), u.data(), kind.data(), star, nb, fluid_row0, dv.data()});
    detail::parallel_for(ctx, nf, detail::mps::ApplyCollisionOp{c.dt, x.data(), u.data(), dv.data(), nb});

    // Step 3: number density, free surface, divergence at x**.
    divergence.resize(n_solve);
    unknown.resize(n_solve);
    detail::parallel_for(ctx, n_solve,
                         detail::mps::DensityDivergenceOp{c, x.data(), u.data(), star, nd, nden.data(),
                                                          divergence.data(), unknown.data()});

    // Step 4: the pressure equation's rows, solved over the ranks' owned rows.
    const std::size_t entries = list_star.num_entries();
    cols.resize(std::max<std::size_t>(entries, 1));
    vals.resize(std::max<std::size_t>(entries, 1));
    row_len.resize(n_solve);
    diag.resize(n_solve);
    rhs.resize(n_solve);
    solution.resize(n_solve);
    const detail::mps::AssembleOp assemble{c,           x.data(),          kind.data(),    nden.data(),
                                           divergence.data(), unknown.data(), star,       nd,
                                           cols.data(), vals.data(),       row_len.data(), diag.data(),
                                           rhs.data()};
    detail::mps::assemble_rows(ctx, n_solve, assemble);
    detail::parallel_for(ctx, n_solve,
                         detail::mps::InitialGuessOp{p.data(), unknown.data(), nd, settings.cg_warm_start,
                                                     solution.data()});
    std::vector<std::uint32_t> owned_rows;
    Halo halo = build_halo(nb, nf_own, source, owned_rows);
    halo.upload(ctx);
    upload(owned_rows_d, owned_rows);
    const detail::SparseRowsView a{n_solve, star.offsets, row_len.data(), cols.data(), vals.data(), diag.data()};
    const detail::CgResult cg =
        solve(a, owned_rows_d.data(), static_cast<std::uint32_t>(owned_rows.size()), halo, solution.data());

    // Step 5: pressures (the owners' for the rows held as copies), gradient and correction of the
    // owned fluid.
    detail::parallel_for(ctx, n_solve,
                         detail::mps::ScatterPressureOp{solution.data(), unknown.data(), nd, p.data()});
    pd.resize(n_solve);
    detail::parallel_for(ctx, n_solve, dd::PressureToDoubleOp{p.data(), nd, pd.data()});
    halo.exchange(ctx, comm, pd.data());
    detail::parallel_for(ctx, halo.recv_all.size(),
                         dd::PressureFromDoubleRowsOp{halo.recv_all.data(), pd.data(), nd, p.data()});
    detail::parallel_for(ctx, nf_own,
                         detail::mps::PressureGradientOp{c, x.data(), p.data(), star, nb, fluid_row0, accel.data()});
    detail::parallel_for(ctx, nf_own, detail::mps::ApplyPressureOp{c.dt, x.data(), u.data(), accel.data(), nb});

    // The rank's own fluid and boundary pressures back to the host.
    x.copy_to_host(hx.data(), ctx.stream());
    u.copy_to_host(hu.data(), ctx.stream());
    p.copy_to_host(hp.data(), ctx.stream());
    nden.copy_to_host(hnden.data(), ctx.stream());
    ctx.synchronize();
    for (std::uint32_t k = 0; k < nf_own; ++k) {
      owned[k].x = hx[nb + k];
      owned[k].u = hu[nb + k];
      owned[k].pressure = hp[nb + k];
      owned[k].number_density = hnden[nb + k];
    }
    // Health over every rank: a bad step is undone on all of them.
    const StepHealth health = step_health(comm, scene, owned, scene.solver.max_speed, book->guard, false);
    const double max_speed = health.max_speed;
    if (!health.ok) {
      owned = before;
      if (moving->active()) place_boundary(steps);  // back with the restored fluid
      throw SimulationError(detail::concat("distributed MPS step ", steps + 1, ": ",
                                           std::isfinite(max_speed) ? "a particle reached " : "a non-finite state (",
                                           max_speed, std::isfinite(max_speed) ? " m/s, above solver.max_speed" : ")"),
                            steps + 1);
    }
    for (std::uint32_t k = 0; k < nb; ++k) boundary_pressure[k] = hp[k];
    dist::migrate(comm, share->slabs, owned);
    steps += 1;
    book->count(stats, *share, steps, health);
    stats.cg_iterations = cg.iterations;
    stats.cg_converged = cg.converged;
    stats.cg_relative_residual = cg.relative_residual;
  }
};

DistributedMpsSolver::DistributedMpsSolver(const dist::Communicator& comm, const Scene& scene, Backend backend,
                                           int axis, int rebalance_every)
    : impl_(std::make_unique<Impl>(comm, scene, backend, axis, rebalance_every, nullptr)) {}
DistributedMpsSolver::DistributedMpsSolver(const dist::Communicator& comm, const Scene& scene, const SolverState& state,
                                           Backend backend, int axis, int rebalance_every)
    : impl_(std::make_unique<Impl>(comm, scene, backend, axis, rebalance_every, &state)) {}
SolverState DistributedMpsSolver::state() const {
  return impl_->share->state(impl_->steps, impl_->book->removed(), impl_->lattice, impl_->domain);
}
DistributedMpsSolver::~DistributedMpsSolver() = default;
void DistributedMpsSolver::step() { impl_->step(); }
void DistributedMpsSolver::set_guard(bool on) { impl_->book->guard = on; }
std::int64_t DistributedMpsSolver::steps_taken() const { return impl_->steps; }
double DistributedMpsSolver::time() const { return static_cast<double>(impl_->steps) * impl_->scene.physics.dt; }
const DistributedMpsStats& DistributedMpsSolver::last_stats() const { return impl_->stats; }
const LatticeConstants& DistributedMpsSolver::lattice() const { return impl_->lattice; }
const dist::SlabDecomposition& DistributedMpsSolver::slabs() const { return impl_->share->slabs; }
const std::vector<dist::Particle>& DistributedMpsSolver::owned() const { return impl_->share->owned; }
const HostParticles& DistributedMpsSolver::boundary() const { return impl_->share->boundary_all; }
std::vector<dist::Particle> DistributedMpsSolver::gather_fluid() const { return impl_->share->gather_all(); }

}  // namespace fgn
