// The MPS step over MPI ranks (include/fgn/distributed_mps.hpp): the operations of
// detail/mps_ops.hpp on each rank's owned and ghost particles, and the conjugate-gradient recurrence
// of host/conjugate_gradient.cpp over the ranks' owned rows.
#include "fgn/distributed_mps.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <unordered_map>

#include "fgn/context.hpp"
#include "fgn/detail/conjugate_gradient.hpp"
#include "fgn/detail/mps_ops.hpp"
#include "fgn/detail/parallel.hpp"
#include "fgn/detail/particle_ops.hpp"
#include "fgn/error.hpp"
#include "fgn/neighbor_search.hpp"
#include "distributed_share.hpp"
#include "mps_ops_launchers.hpp"


namespace fgn {
namespace {

// Values of the rows this rank holds but does not own, from the ranks that own them.
struct Halo {
  std::vector<std::vector<std::uint32_t>> send_rows;  // per rank: my owned rows it wants, in its order
  std::vector<std::vector<std::uint32_t>> recv_rows;  // per rank: my rows it owns, in the same order
  void exchange(const dist::Communicator& comm, double* v) const {
    std::vector<std::vector<std::uint8_t>> send(send_rows.size());
    for (std::size_t s = 0; s < send_rows.size(); ++s) {
      send[s].resize(send_rows[s].size() * sizeof(double));
      for (std::size_t k = 0; k < send_rows[s].size(); ++k)
        std::memcpy(send[s].data() + k * sizeof(double), &v[send_rows[s][k]], sizeof(double));
    }
    const auto got = comm.exchange(send);
    for (std::size_t s = 0; s < recv_rows.size(); ++s) {
      FGN_EXPECTS(got[s].size() == recv_rows[s].size() * sizeof(double), "distributed MPS: rank ", s, " sent ",
                  got[s].size() / sizeof(double), " halo values, expected ", recv_rows[s].size());
      for (std::size_t k = 0; k < recv_rows[s].size(); ++k)
        std::memcpy(&v[recv_rows[s][k]], got[s].data() + k * sizeof(double), sizeof(double));
    }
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
  Context ctx{Backend::cpu};
  std::unique_ptr<MovingBoundary> moving;
  CellGrid boundary_grid{MemorySpace::host}, fluid_grid{MemorySpace::host};
  NeighborList list_n{MemorySpace::host}, list_star{MemorySpace::host};
  std::vector<Vec3> x, u, accel, dv;
  std::vector<ParticleKind> kind;
  std::vector<float> p, nden, divergence, vals;
  std::vector<std::uint32_t> id, cols, row_len;
  std::vector<std::uint8_t> unknown;
  std::vector<double> diag, rhs, solution;
  std::int64_t steps = 0;
  std::unique_ptr<DistributedBookkeeping> book;
  DistributedMpsStats stats;

  Impl(const dist::Communicator& cm, const Scene& s, int axis, int every, const SolverState* saved)
      : comm(cm), scene(s), settings(s.solver.mps), rebalance_every(every) {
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
    moving = std::make_unique<MovingBoundary>(ctx, s, share->boundary_all.size());
    const GridSpec spec = make_grid(domain.min, domain.max, c.re_lap);
    boundary_grid.set_spec(spec);
    fluid_grid.set_spec(spec);
    place_boundary(steps);
    book->count(stats, *share, steps, StepHealth{});
  }

  // The boundary at step k's time (moving bodies placed there; every rank its share), binned.
  void place_boundary(std::int64_t k) {
    share->place_boundary(ctx, *moving, static_cast<double>(k) * c.dt);
    bin_boundary();
  }

  void bin_boundary() {
    std::vector<Vec3> bx;
    bx.reserve(share->boundary_local.size());
    for (std::uint32_t i : share->boundary_local) bx.push_back(share->boundary_all.position[i]);
    boundary_grid.bin_async(ctx, {bx.data(), bx.size()}, 0);
  }

  // The halo of the solver rows [0, ns) whose particles this rank holds but does not own.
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
    const std::uint32_t n = static_cast<std::uint32_t>(x.size());
    for (std::uint32_t i = nd_local; i < n; ++i) {
      const std::uint32_t r = i - nd_local;
      int owner;
      if (i < nb) owner = slabs.owner(x[i]);                               // walls: by position
      else if (i < nb + nf_own) owner = comm.rank();                       // owned fluid
      else owner = source[i - nb - nf_own];                                // ghost fluid: its sender
      if (owner == comm.rank()) {
        owned_rows.push_back(r);
        row_of_id.emplace(id[i], r);
      } else {
        want[static_cast<std::size_t>(owner)].push_back(id[i]);
        h.recv_rows[static_cast<std::size_t>(owner)].push_back(r);
      }
    }
    std::vector<std::vector<std::uint8_t>> send(ranks);
    for (std::size_t s = 0; s < ranks; ++s) send[s] = bytes_of(want[s]);
    const auto asked = comm.exchange(send);
    for (std::size_t s = 0; s < ranks; ++s) {
      const std::size_t k = asked[s].size() / sizeof(std::uint32_t);
      for (std::size_t j = 0; j < k; ++j) {
        std::uint32_t wanted;
        std::memcpy(&wanted, asked[s].data() + j * sizeof(std::uint32_t), sizeof wanted);
        const auto it = row_of_id.find(wanted);
        FGN_EXPECTS(it != row_of_id.end(), "distributed MPS: rank ", s, " asked rank ", comm.rank(), " for particle ",
                    wanted, ", which it does not own");
        h.send_rows[s].push_back(it->second);
      }
    }
    return h;
  }

  // MpsSolver's recurrence (host/conjugate_gradient.cpp) on the owned rows; the other rows' entries
  // of x, u and m come from their owners before each product.
  detail::CgResult solve(const detail::SparseRowsView& a, const std::vector<std::uint32_t>& rows, const Halo& halo,
                         double* xs) const {
    const std::size_t ns = a.rows;
    std::vector<double> r(ns, 0), uu(ns, 0), w(ns, 0), m(ns, 0), nn(ns, 0), z(ns, 0), q(ns, 0), s(ns, 0), pp(ns, 0),
        dinv(ns, 1.0);
    const detail::CgVectors v{r.data(), uu.data(), w.data(), m.data(), nn.data(), z.data(), q.data(), s.data(),
                              pp.data(), dinv.data(), nullptr, nullptr, nullptr, nullptr};
    const auto spmv = [&](double* in, double* out) {
      halo.exchange(comm, in);
      for (std::uint32_t i : rows) out[i] = detail::spmv_row(a, i, in);
    };
    const double* b = rhs.data();
    spmv(xs, nn.data());
    double bb = 0, g = 0, d = 0, rr = 0;
    for (std::uint32_t i : rows) {
      dinv[i] = settings.cg_jacobi ? 1.0 / a.diag[i] : 1.0;
      r[i] = b[i] - nn[i];
      uu[i] = dinv[i] * r[i];
      bb += b[i] * b[i];
    }
    spmv(uu.data(), w.data());
    for (std::uint32_t i : rows) {
      m[i] = dinv[i] * w[i];
      g += r[i] * uu[i];
      d += w[i] * uu[i];
      rr += r[i] * r[i];
    }
    bb = comm.sum(bb);
    std::vector<detail::CgScalars> sc(static_cast<std::size_t>(settings.cg_max_iterations) + 2);
    sc[0] = {comm.sum(g), comm.sum(d), comm.sum(rr), 0.0};
    const double tol2 = settings.cg_tolerance * settings.cg_tolerance;
    const double threshold2 = settings.cg_relative ? tol2 * bb : tol2;
    int done = sc[0].rho <= threshold2 ? 1 : 0;
    int it = 0;
    while (!done) {
      spmv(m.data(), nn.data());
      double alpha, beta;
      if (!detail::cg_step_lengths(sc.data(), it, alpha, beta)) {
        done = 3;
        break;
      }
      g = d = rr = 0;
      for (std::uint32_t i : rows) {
        const detail::CgSums cs = detail::cg_update_row(v, i, alpha, beta, xs);
        g += cs.gamma;
        d += cs.delta;
        rr += cs.rho;
      }
      sc[static_cast<std::size_t>(it)].alpha = alpha;
      sc[static_cast<std::size_t>(it) + 1] = {comm.sum(g), comm.sum(d), comm.sum(rr), 0.0};
      ++it;
      if (sc[static_cast<std::size_t>(it)].rho <= threshold2) done = 1;
      else if (it >= settings.cg_max_iterations) done = 2;
    }
    spmv(xs, nn.data());
    double res2 = 0;
    for (std::uint32_t i : rows) res2 += (b[i] - nn[i]) * (b[i] - nn[i]);
    detail::CgResult out;
    out.iterations = it;
    out.converged = done == 1;
    out.b_norm = std::sqrt(bb);
    out.residual_norm = std::sqrt(comm.sum(res2));
    out.relative_residual = out.b_norm > 0 ? out.residual_norm / out.b_norm : 0.0;
    return out;
  }

  void step() {
    book->remove_due(*share, steps, domain);
    if (share->rebalance_when_due(steps, rebalance_every)) {
      bin_boundary();
    } else if (moving->active()) {  // the walls, at t^n since the last step, have moved: this rank's again
      share->select_boundary();
      bin_boundary();
    }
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
    x.resize(n);
    u.resize(n);
    kind.resize(n);
    p.resize(n);
    nden.resize(n);
    id.resize(n);
    for (std::uint32_t k = 0; k < nb; ++k) {
      const std::uint32_t i = boundary_local[k];
      x[k] = boundary_all.position[i];
      u[k] = boundary_all.velocity[i];
      kind[k] = boundary_all.kind[i];
      p[k] = boundary_pressure[k];
      nden[k] = 0.f;
      id[k] = i;
    }
    for (std::uint32_t k = 0; k < nf; ++k) {
      const dist::Particle& q = k < nf_own ? owned[k] : ghosts[k - nf_own];
      x[nb + k] = q.x;
      u[nb + k] = q.u;
      kind[nb + k] = ParticleKind::fluid;
      p[nb + k] = q.pressure;
      nden[nb + k] = q.number_density;
      id[nb + k] = q.id;
    }
    accel.resize(nf);
    dv.resize(nf);

    // Step 1: viscosity at xⁿ, advection (owned and ghost fluid alike).
    const Span<const Vec3> fluid_x(x.data() + nb, nf);
    fluid_grid.bin_async(ctx, fluid_x, nb);
    find_neighbors(ctx, {fluid_x, nb}, c.re_lap, {&boundary_grid, &fluid_grid}, list_n);
    const detail::mps::NeighborRows rows_n{list_n.offsets().data(), list_n.indices().data()};
    detail::parallel_for(ctx, nf, detail::mps::ViscosityOp{c, x.data(), u.data(), rows_n, nb, accel.data()});
    detail::parallel_for(ctx, nf, detail::mps::AdvectOp{c.dt, x.data(), u.data(), accel.data(), nb});
    if (moving->active()) {  // the walls to t^{n+1} for everything at x* (this step's share of them)
      moving->place(ctx, share->boundary_all.position.data(), share->boundary_all.velocity.data(),
                    static_cast<double>(steps + 1) * c.dt);
      for (std::uint32_t k = 0; k < nb; ++k) {
        x[k] = boundary_all.position[boundary_local[k]];
        u[k] = boundary_all.velocity[boundary_local[k]];
      }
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
                         detail::mps::DensityDivergenceOp{c, x.data(), u.data(), star, nd, nden.data(), divergence.data(),
                                                          unknown.data()});

    // Step 4: the pressure equation's rows, solved over the ranks' owned rows.
    const std::size_t entries = list_star.num_entries();
    cols.resize(std::max<std::size_t>(entries, 1));
    vals.resize(std::max<std::size_t>(entries, 1));
    row_len.resize(n_solve);
    diag.resize(n_solve);
    rhs.resize(n_solve);
    solution.resize(n_solve);
    const detail::mps::AssembleOp assemble{c,           x.data(),      kind.data(), nden.data(), divergence.data(),
                                           unknown.data(), star,       nd,          cols.data(), vals.data(),
                                           row_len.data(), diag.data(), rhs.data()};
    detail::parallel_for_cpu(n_solve, assemble);
    detail::parallel_for(ctx, n_solve,
                         detail::mps::InitialGuessOp{p.data(), unknown.data(), nd, settings.cg_warm_start, solution.data()});
    std::vector<std::uint32_t> owned_rows;
    const Halo halo = build_halo(nb, nf_own, source, owned_rows);
    const detail::SparseRowsView a{n_solve, star.offsets, row_len.data(), cols.data(), vals.data(), diag.data()};
    const detail::CgResult cg = solve(a, owned_rows, halo, solution.data());

    // Step 5: pressures (the owners' for the rows held as copies), gradient and correction of the
    // owned fluid.
    detail::parallel_for(ctx, n_solve, detail::mps::ScatterPressureOp{solution.data(), unknown.data(), nd, p.data()});
    std::vector<double> pd(n_solve, 0.0);
    for (std::uint32_t r : owned_rows) pd[r] = p[nd + r];
    halo.exchange(comm, pd.data());
    for (const auto& from : halo.recv_rows)
      for (std::uint32_t r : from) p[nd + r] = static_cast<float>(pd[r]);
    detail::parallel_for(ctx, nf_own,
                         detail::mps::PressureGradientOp{c, x.data(), p.data(), star, nb, fluid_row0, accel.data()});
    detail::parallel_for(ctx, nf_own, detail::mps::ApplyPressureOp{c.dt, x.data(), u.data(), accel.data(), nb});

    for (std::uint32_t k = 0; k < nf_own; ++k) {
      owned[k].x = x[nb + k];
      owned[k].u = u[nb + k];
      owned[k].pressure = p[nb + k];
      owned[k].number_density = nden[nb + k];
    }
    // Health over every rank: a bad step is undone on all of them.
    const StepHealth health = step_health(comm, owned, scene.solver.max_speed, book->guard, false);
    const double max_speed = health.max_speed;
    if (!health.ok) {
      owned = before;
      if (moving->active()) place_boundary(steps);  // back with the restored fluid
      throw SimulationError(detail::concat("distributed MPS step ", steps + 1, ": ",
                                           std::isfinite(max_speed) ? "a particle reached " : "a non-finite state (",
                                           max_speed, std::isfinite(max_speed) ? " m/s, above solver.max_speed" : ")"),
                            steps + 1);
    }
    for (std::uint32_t k = 0; k < nb; ++k) boundary_pressure[k] = p[k];
    dist::migrate(comm, share->slabs, owned);
    steps += 1;
    book->count(stats, *share, steps, health);
    stats.cg_iterations = cg.iterations;
    stats.cg_converged = cg.converged;
    stats.cg_relative_residual = cg.relative_residual;
  }
};

DistributedMpsSolver::DistributedMpsSolver(const dist::Communicator& comm, const Scene& scene, int axis,
                                           int rebalance_every)
    : impl_(std::make_unique<Impl>(comm, scene, axis, rebalance_every, nullptr)) {}
DistributedMpsSolver::DistributedMpsSolver(const dist::Communicator& comm, const Scene& scene, const SolverState& state,
                                           int axis, int rebalance_every)
    : impl_(std::make_unique<Impl>(comm, scene, axis, rebalance_every, &state)) {}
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
