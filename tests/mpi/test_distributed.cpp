// The domain decomposition under mpirun (1, 2 and 4 ranks, tests/CMakeLists.txt): balanced slabs,
// migration that neither loses nor duplicates a particle while particles wander across several
// slabs, ghosts equal to a brute-force selection from every rank's particles, and the distributed
// MPS solver against the single-rank one. Every rank runs
// every test; a test fails on every rank when it fails on one.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <optional>
#include <random>
#include <vector>

#include "fgn/context.hpp"
#include "fgn/distributed.hpp"
#include "fgn/distributed_fgn.hpp"
#include "fgn/distributed_mps.hpp"
#include "fgn/fgn_solver.hpp"
#include "fgn/nn/model.hpp"
#include "fgn/mps.hpp"
#include "fgn/scene.hpp"
#include "test_util.hpp"

namespace fgn::dist {
namespace {

// Every rank's particles, on every rank (through exchange: everyone sends everything to everyone).
std::vector<Particle> all_particles(const Communicator& comm, const std::vector<Particle>& mine) {
  std::vector<std::uint8_t> bytes(mine.size() * sizeof(Particle));
  if (!mine.empty()) std::memcpy(bytes.data(), mine.data(), bytes.size());
  const std::vector<std::vector<std::uint8_t>> send(static_cast<std::size_t>(comm.size()), bytes);
  std::vector<Particle> out;
  for (const auto& b : comm.exchange(send)) {
    const std::size_t n = b.size() / sizeof(Particle), at = out.size();
    out.resize(at + n);
    if (n > 0) std::memcpy(out.data() + at, b.data(), b.size());
  }
  return out;
}

std::vector<std::uint32_t> sorted_ids(const std::vector<Particle>& ps) {
  std::vector<std::uint32_t> ids;
  for (const Particle& p : ps) ids.push_back(p.id);
  std::sort(ids.begin(), ids.end());
  return ids;
}

// Rank r starts with the particles of ids ≡ r (mod size), uniform in the box [0, 4] × [0, 1]².
std::vector<Particle> scattered(const Communicator& comm, std::uint32_t total, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<float> ux(0.f, 4.f), u1(0.f, 1.f);
  std::vector<Particle> mine;
  for (std::uint32_t i = 0; i < total; ++i) {
    Particle p;
    p.x = {ux(rng), u1(rng), u1(rng)};
    p.u = {u1(rng), 0.f, 0.f};
    p.pressure = static_cast<float>(i);
    p.id = i;
    if (static_cast<int>(i % static_cast<std::uint32_t>(comm.size())) == comm.rank()) mine.push_back(p);
  }
  return mine;
}

// ctest names the rank count it launched (FGN_EXPECT_RANKS), so a run that fell back to one rank
// does not pass for a parallel one.
TEST(Distributed, RunsOnTheRanksLaunched) {
  const char* expected = std::getenv("FGN_EXPECT_RANKS");
  if (!expected) GTEST_SKIP() << "FGN_EXPECT_RANKS not set";
  EXPECT_TRUE(mpi_available() || std::atoi(expected) == 1);
  EXPECT_EQ(Communicator::world().size(), std::atoi(expected));
}

TEST(Distributed, ReductionsAndExchange) {
  const Communicator comm = Communicator::world();
  EXPECT_EQ(comm.sum(static_cast<std::uint64_t>(comm.rank() + 1)),
            static_cast<std::uint64_t>(comm.size() * (comm.size() + 1) / 2));
  EXPECT_DOUBLE_EQ(comm.max(static_cast<double>(comm.rank())), comm.size() - 1.0);
  const std::vector<std::uint64_t> v = comm.sum(std::vector<std::uint64_t>{1, static_cast<std::uint64_t>(comm.rank())});
  EXPECT_EQ(v[0], static_cast<std::uint64_t>(comm.size()));
  // Rank r sends r + s bytes of value r to rank s.
  std::vector<std::vector<std::uint8_t>> send(static_cast<std::size_t>(comm.size()));
  for (int s = 0; s < comm.size(); ++s) send[static_cast<std::size_t>(s)].assign(static_cast<std::size_t>(comm.rank() + s), static_cast<std::uint8_t>(comm.rank()));
  const auto got = comm.exchange(send);
  for (int r = 0; r < comm.size(); ++r) {
    EXPECT_EQ(got[static_cast<std::size_t>(r)].size(), static_cast<std::size_t>(r + comm.rank()));
    for (std::uint8_t b : got[static_cast<std::size_t>(r)]) EXPECT_EQ(b, r);
  }
}

TEST(Distributed, BalancedSlabsShareTheParticles) {
  const Communicator comm = Communicator::world();
  const std::uint32_t total = 20000;
  std::vector<Particle> mine = scattered(comm, total, 1);
  std::vector<Vec3> x;
  for (const Particle& p : mine) x.push_back(p.x);
  const SlabDecomposition slabs = SlabDecomposition::balanced(comm, {x.data(), x.size()}, 0);
  ASSERT_EQ(slabs.ranks(), comm.size());
  for (int r = 1; r < comm.size(); ++r) EXPECT_LE(slabs.lo(r), slabs.hi(r));
  migrate(comm, slabs, mine);
  // Uniform over 4 m in 65,536 bins: about 0.3 particles a bin, so every share is within a few.
  const double share = static_cast<double>(total) / comm.size();
  EXPECT_NEAR(static_cast<double>(mine.size()), share, 0.002 * total) << "rank " << comm.rank();
  for (const Particle& p : mine) EXPECT_EQ(slabs.owner(p.x), comm.rank());
}

TEST(Distributed, MigrationNeitherLosesNorDuplicates) {
  const Communicator comm = Communicator::world();
  const std::uint32_t total = 5000;
  std::vector<Particle> mine = scattered(comm, total, 2);
  const std::vector<Particle> start = all_particles(comm, mine);
  std::vector<Vec3> x;
  for (const Particle& p : mine) x.push_back(p.x);
  SlabDecomposition slabs = SlabDecomposition::balanced(comm, {x.data(), x.size()}, 0);
  std::mt19937_64 rng(100 + static_cast<std::uint64_t>(comm.rank()));
  std::normal_distribution<float> jump(0.f, 1.f);  // about a slab width at 4 ranks: crossings of several slabs
  for (int round = 0; round < 20; ++round) {
    for (Particle& p : mine) p.x.x += jump(rng);
    migrate(comm, slabs, mine);
    // EXPECT, not ASSERT: a rank that left the test early would leave the others waiting in a collective.
    std::size_t misplaced = 0;
    for (const Particle& p : mine) misplaced += slabs.owner(p.x) != comm.rank() ? 1 : 0;
    EXPECT_EQ(misplaced, 0u) << "round " << round;
    EXPECT_EQ(comm.sum(static_cast<std::uint64_t>(mine.size())), total) << "round " << round;
    if (round == 10) {  // rebalance on the shifted distribution
      x.clear();
      for (const Particle& p : mine) x.push_back(p.x);
      slabs = SlabDecomposition::balanced(comm, {x.data(), x.size()}, 0);
      migrate(comm, slabs, mine);
    }
  }
  const std::vector<Particle> end = all_particles(comm, mine);
  EXPECT_EQ(sorted_ids(end), sorted_ids(start));
  // Each particle arrives with its fields: the pressure still carries its id.
  for (const Particle& p : mine) EXPECT_EQ(p.pressure, static_cast<float>(p.id));
}

TEST(Distributed, GhostsAreTheOtherRanksParticlesNearTheSlab) {
  const Communicator comm = Communicator::world();
  std::vector<Particle> mine = scattered(comm, 4000, 3);
  std::vector<Vec3> x;
  for (const Particle& p : mine) x.push_back(p.x);
  const SlabDecomposition slabs = SlabDecomposition::balanced(comm, {x.data(), x.size()}, 0);
  migrate(comm, slabs, mine);
  for (const float width : {0.f, 0.155f, 2.5f}) {  // none, a Laplacian radius at l0 = 0.05 m, beyond a neighbour
    const std::vector<Particle> ghosts = gather_ghosts(comm, slabs, mine, width);
    std::vector<Particle> expected;
    const float lo = slabs.lo(comm.rank()), hi = slabs.hi(comm.rank());
    for (const Particle& p : all_particles(comm, mine))
      if (slabs.owner(p.x) != comm.rank() && p.x.x >= lo - width && p.x.x < hi + width) expected.push_back(p);
    EXPECT_EQ(sorted_ids(ghosts), sorted_ids(expected)) << "width " << width;
    if (comm.size() == 1) {
      EXPECT_TRUE(ghosts.empty());
    }
  }
}

TEST(Distributed, EmptyRanksAndNoParticles) {
  const Communicator comm = Communicator::world();
  std::vector<Particle> mine;
  std::vector<Vec3> x;
  const SlabDecomposition none = SlabDecomposition::balanced(comm, {x.data(), x.size()}, 2);
  EXPECT_EQ(none.ranks(), comm.size());
  migrate(comm, none, mine);
  EXPECT_TRUE(mine.empty());
  // All particles on rank 0 at one point: they stay together on one rank.
  if (comm.rank() == 0)
    for (std::uint32_t i = 0; i < 10; ++i) mine.push_back({{1.f, 1.f, 1.f}, {}, 0.f, 0.f, i});
  for (const Particle& p : mine) x.push_back(p.x);
  const SlabDecomposition one = SlabDecomposition::balanced(comm, {x.data(), x.size()}, 0);
  migrate(comm, one, mine);
  EXPECT_EQ(comm.sum(static_cast<std::uint64_t>(mine.size())), 10u);
  EXPECT_TRUE(mine.empty() || mine.size() == 10u);
}

// A dam collapse in a long narrow tank: 512 fluid particles, the column at the left end, so the
// front crosses the slabs of 2 and 4 ranks.
const char* dam_json = R"({"physics": {"l0": 0.05, "dt": 0.002},
  "container": {"min": [0.025, 0.025, 0.025], "max": [2.025, 0.225, 0.625]},
  "fluid": [{"min": [0.025, 0.025, 0.025], "max": [0.825, 0.225, 0.425]}]})";

// How far a distributed run's particles are from the single-rank solver's, matched by id, after
// `steps` steps of both (measured on rank 0; `root` false elsewhere).
struct Gap {
  bool root = false;
  double x = 0, u = 0, moved = 0;  // largest |Δx| (m), |Δu| (m/s); largest travel from the start (m)
};

template <class Single, class Multi>
Gap run_both(const Communicator& comm, Single& single, Multi& multi, const HostParticles& initial, int steps) {
  for (int k = 0; k < steps; ++k) {
    single.step();
    multi.step();
  }
  const std::vector<Particle> all = multi.gather_fluid();  // on rank 0
  EXPECT_EQ(multi.last_stats().fluid, single.particles().fluid_count());
  Gap g;
  if (comm.rank() != 0) {
    EXPECT_TRUE(all.empty());
    return g;
  }
  g.root = true;
  const HostParticles h = single.particles().to_host();
  std::vector<std::uint32_t> ids(h.size());
  single.particles().id.copy_to_host(ids.data());
  EXPECT_EQ(all.size(), h.counts().fluid);
  constexpr std::size_t none = ~std::size_t{0};
  std::vector<std::size_t> row(initial.size(), none);  // by id (emitted particles' ids come after)
  for (std::size_t i = h.counts().boundary(); i < h.size(); ++i) {
    if (ids[i] >= row.size()) row.resize(ids[i] + 1, none);
    row[ids[i]] = i;
  }
  for (std::size_t k = 0; k < all.size(); ++k) {
    if (k > 0) {
      EXPECT_LT(all[k - 1].id, all[k].id);  // each fluid id once
    }
    // The same particles as the single run's (both removed the same ones).
    if (all[k].id >= row.size() || row[all[k].id] == none) {
      ADD_FAILURE() << "particle " << all[k].id << " is not in the single-rank run";
      continue;
    }
    const std::size_t i = row[all[k].id];
    g.x = std::max(g.x, static_cast<double>(norm(all[k].x - h.position[i])));
    g.u = std::max(g.u, static_cast<double>(norm(all[k].u - h.velocity[i])));
    if (all[k].id < initial.size())
      g.moved = std::max(g.moved, static_cast<double>(norm(all[k].x - initial.position[all[k].id])));
  }
  return g;
}

// The distributed solver equals MpsSolver: every particle once, at the same place to within the
// rounding of sums taken in another order (neighbour lists, the CG's dot products).
TEST(DistributedMps, EqualsTheSingleRankSolver) {
  const Communicator comm = Communicator::world();
  const Scene scene = parse_scene(dam_json, "dam.json");
  const HostParticles initial = build_particles(scene);
  Context ctx(Backend::cpu);
  MpsSolver single(ctx, scene, initial);
  DistributedMpsSolver multi(comm, scene, Backend::cpu, 0, 25);  // rebalanced twice on the way
  const Gap g = run_both(comm, single, multi, initial, 60);
  EXPECT_GT(multi.last_stats().cg_iterations, 0);
  EXPECT_TRUE(multi.last_stats().cg_converged);
  if (!g.root) return;
  EXPECT_LT(g.x, 1e-5) << comm.size() << " ranks";  // 1 rank: 7e-8 m, 2: 4e-7 m, 4: 7e-7 m
  EXPECT_LT(g.u, 1e-3) << comm.size() << " ranks";
  EXPECT_GT(g.moved, 0.05);  // the column did collapse
  std::printf("distributed MPS on %d ranks after 60 steps: max |dx| %.3g m, max |du| %.3g m/s\n", comm.size(), g.x, g.u);
}

// Without a rebalancing schedule the slabs follow the collapsing column on drift alone: whenever
// the largest share passes 1.2 times the mean (checked every 10 steps), and the run still equals
// the single-rank one (every particle once, the same ones).
TEST(DistributedMps, RebalancesOnDrift) {
  const Communicator comm = Communicator::world();
  const Scene scene = parse_scene(dam_json, "dam.json");
  const HostParticles initial = build_particles(scene);
  Context ctx(Backend::cpu);
  MpsSolver single(ctx, scene, initial);
  DistributedMpsSolver multi(comm, scene, Backend::cpu, 0, 0);
  EXPECT_EQ(multi.last_stats().rebalances, 1u);  // the first share
  double worst = 0;
  for (int k = 0; k < 150; ++k) {
    const Gap g = run_both(comm, single, multi, initial, 1);
    const auto mine = static_cast<std::uint64_t>(multi.owned().size());
    const double share = comm.max(static_cast<double>(mine)) / (static_cast<double>(comm.sum(mine)) / comm.size());
    worst = std::max(worst, share);
    if (g.root && k < 40) {  // (later the collapse amplifies rounding beyond 1e-5 m on any number of ranks)
      EXPECT_LT(g.x, 1e-5) << "step " << k + 1;
    }
  }
  // On 2 ranks the shares stay within 5 % (the cut runs through the column, whose halves spread
  // alike): the first share is the only one. On 4 the front's slab fills up and is cut again.
  if (comm.size() <= 2) {
    EXPECT_EQ(multi.last_stats().rebalances, 1u) << comm.size() << " ranks";
  } else {
    EXPECT_GT(multi.last_stats().rebalances, 1u) << comm.size() << " ranks";
  }
  EXPECT_LT(worst, 1.5) << comm.size() << " ranks";  // 1.2 plus what 10 steps of drift add
  if (comm.rank() == 0)
    std::printf("%d ranks: %llu rebalances in 150 steps, largest share %.3f of the mean\n", comm.size(),
                static_cast<unsigned long long>(multi.last_stats().rebalances), worst);
}

// The distributed FGN run equals FgnSolver's with the shipped model, particle by particle.
TEST(DistributedFgn, EqualsTheSingleRankSolver) {
  const Communicator comm = Communicator::world();
  const Scene scene = parse_scene(dam_json, "dam.json");
  const HostParticles initial = build_particles(scene);
  const std::string path = std::string(FGN_SOURCE_DIR) + "/models/fgn_default.h5";
  const nn::FgnModel model = nn::load_model(path);
  EXPECT_NEAR(distributed_fgn_ghost_width_l0(model, 2.1f), 12.25f + 1.75f, 1e-4f);
  Context ctx(Backend::cpu);
  FgnSolver single(ctx, scene, initial, model, path);
  DistributedFgnSolver multi(comm, scene, model, path, Backend::cpu, 0, 25);
  const Gap g = run_both(comm, single, multi, initial, 40);
  if (!g.root) return;
  EXPECT_LT(g.x, 1e-5) << comm.size() << " ranks";
  EXPECT_GT(g.moved, 0.02);
  std::printf("distributed FGN on %d ranks after 40 steps: max |dx| %.3g m\n", comm.size(), g.x);
}

// A sink at the column's foot, in the front's way, drains the same particles as in the single-rank
// run; both solvers. (MPS 40 steps, FGN 30: later the collapse amplifies the rounding of the ranks'
// different summation orders beyond 1e-5 m, with or without a sink; tests/cli/mpi_simulate.sh says
// how fast.)
TEST(DistributedSinks, DrainAsTheSingleRankSolvers) {
  const Communicator comm = Communicator::world();
  Scene scene = parse_scene(dam_json, "dam.json");
  Sink sink;
  sink.box = {{0.78f, 0.f, 0.f}, {1.4f, 0.3f, 0.12f}};
  scene.sinks.push_back(sink);
  const HostParticles initial = build_particles(scene);
  Context ctx(Backend::cpu);
  {
    MpsSolver single(ctx, scene, initial);
    DistributedMpsSolver multi(comm, scene, Backend::cpu, 0, 25);
    const Gap g = run_both(comm, single, multi, initial, 40);
    EXPECT_GT(multi.last_stats().drained, 0u);
    EXPECT_EQ(multi.last_stats().drained, single.last_stats().drained);
    EXPECT_EQ(multi.last_stats().removed, single.last_stats().removed);
    if (g.root) {
    EXPECT_LT(g.x, 1e-5) << comm.size() << " ranks";
  }
  }
  const std::string path = std::string(FGN_SOURCE_DIR) + "/models/fgn_default.h5";
  const nn::FgnModel model = nn::load_model(path);
  FgnSolver single(ctx, scene, initial, model, path);
  DistributedFgnSolver multi(comm, scene, model, path, Backend::cpu, 0, 25);
  const Gap g = run_both(comm, single, multi, initial, 30);
  EXPECT_GT(multi.last_stats().drained, 0u);
  EXPECT_EQ(multi.last_stats().drained, single.last_stats().drained);
  if (g.root) {
    EXPECT_LT(g.x, 1e-5) << comm.size() << " ranks";
  }
}

// An emitter above a shallow pool, its layers straddling the slabs of 2 and 4 ranks: the same
// particles let in (ids, places) as by the single-rank solvers, the inflow buffer included.
const char* emitter_json = R"({"physics": {"l0": 0.05, "dt": 0.002},
  "container": {"min": [0.025, 0.025, 0.025], "max": [2.025, 0.225, 0.625]},
  "fluid": [{"min": [0.025, 0.025, 0.025], "max": [2.025, 0.225, 0.125]}],
  "emitters": [{"shape": "rect", "center": [1.0, 0.125, 0.45], "velocity": [0, 0, -2], "size": [0.6, 0.15]}]})";

TEST(DistributedEmitters, LetInAsTheSingleRankSolvers) {
  const Communicator comm = Communicator::world();
  const Scene scene = parse_scene(emitter_json, "emitter.json");
  const HostParticles initial = build_particles(scene);
  Context ctx(Backend::cpu);
  {
    MpsSolver single(ctx, scene, initial);
    DistributedMpsSolver multi(comm, scene, Backend::cpu, 0, 25);
    const Gap g = run_both(comm, single, multi, initial, 40);
    EXPECT_EQ(multi.last_stats().emitted, 4u * 36u);  // a layer of 12 x 3 every 0.025 s from t = 0
    EXPECT_EQ(multi.last_stats().emitted, single.last_stats().emitted);
    if (g.root) {
      EXPECT_LT(g.x, 1e-5) << comm.size() << " ranks";
    }
  }
  const std::string path = std::string(FGN_SOURCE_DIR) + "/models/fgn_default.h5";
  const nn::FgnModel model = nn::load_model(path);
  FgnSolver single(ctx, scene, initial, model, path);
  DistributedFgnSolver multi(comm, scene, model, path, Backend::cpu, 0, 25);
  const Gap g = run_both(comm, single, multi, initial, 40);
  EXPECT_EQ(multi.last_stats().emitted, single.last_stats().emitted);
  if (g.root) {
    EXPECT_LT(g.x, 1e-5) << comm.size() << " ranks";
  }
}

// A long tank shaken along the slab axis with an obstacle pushed through the water across the
// slabs of 2 and 4 ranks: the walls cross the cuts every step.
const char* moving_json = R"({"physics": {"l0": 0.05, "dt": 0.002},
  "container": {"min": [0.025, 0.025, 0.025], "max": [2.025, 0.225, 0.625],
                "motion": {"oscillation": {"amplitude": [0.05, 0, 0], "period": 0.4}}},
  "fluid": [{"min": [0.025, 0.025, 0.025], "max": [2.025, 0.225, 0.225], "cut_obstacles": true}],
  "obstacles": [{"shape": "box", "min": [0.725, 0.075, 0.125], "max": [0.875, 0.175, 0.425],
                 "motion": {"path": [[0, 0, 0, 0], [1, 0.5, 0, 0]]}}]})";

// How far a distributed run's boundary (positions and velocities) is from the single-rank solver's.
template <class Single, class Multi>
double boundary_gap(const Single& single, const Multi& multi) {
  const HostParticles h = single.particles().to_host();
  const HostParticles& b = multi.boundary();
  EXPECT_EQ(b.size(), h.counts().boundary());
  double gap = 0;
  for (std::size_t i = 0; i < std::min(b.size(), h.size()); ++i)
    gap = std::max(gap, static_cast<double>(norm(b.position[i] - h.position[i]) + norm(b.velocity[i] - h.velocity[i])));
  return gap;
}

// Both solvers: the walls where the single-rank solver puts them (the same operation at the same
// times), the fluid as in the single-rank run. (Resuming such a run: tests/cli/mpi_simulate.sh.)
TEST(DistributedMovingBoundaries, MoveAsInTheSingleRankSolvers) {
  const Communicator comm = Communicator::world();
  const Scene scene = parse_scene(moving_json, "moving.json");
  ASSERT_TRUE(has_moving_boundaries(scene));
  const HostParticles initial = build_particles(scene);
  Context ctx(Backend::cpu);
  {
    MpsSolver single(ctx, scene, initial);
    DistributedMpsSolver multi(comm, scene, Backend::cpu, 0, 25);
    const Gap g = run_both(comm, single, multi, initial, 60);
    EXPECT_EQ(boundary_gap(single, multi), 0.0);
    if (g.root) {
      EXPECT_LT(g.x, 1e-5) << comm.size() << " ranks";
      EXPECT_GT(g.moved, 0.01);
      std::printf("distributed MPS, moving boundaries, on %d ranks after 60 steps: max |dx| %.3g m\n", comm.size(), g.x);
    }
  }
  const std::string path = std::string(FGN_SOURCE_DIR) + "/models/fgn_default.h5";
  const nn::FgnModel model = nn::load_model(path);
  FgnSolver single(ctx, scene, initial, model, path);
  DistributedFgnSolver multi(comm, scene, model, path, Backend::cpu, 0, 25);
  const Gap g = run_both(comm, single, multi, initial, 40);
  EXPECT_EQ(boundary_gap(single, multi), 0.0);
  if (g.root) {
    EXPECT_LT(g.x, 1e-5) << comm.size() << " ranks";
    EXPECT_GT(g.moved, 0.005);
    std::printf("distributed FGN, moving boundaries, on %d ranks after 40 steps: max |dx| %.3g m\n", comm.size(), g.x);
  }
}

// Guard mode: a run faster than solver.max_speed goes on with the runaway particles slowed to it,
// as in the single-rank run; without the guard the same step stops every rank.
template <class Single, class Multi>
void expect_guarded_alike(const Communicator& comm, Single& single, Multi& multi, Multi& strict,
                          const HostParticles& initial, std::optional<float> speed_bound) {
  single.set_guard(true);
  multi.set_guard(true);
  std::uint64_t clamped_single = 0, clamped_multi = 0;
  for (int k = 0; k < 60; ++k) {
    single.step();
    multi.step();
    clamped_single += single.last_stats().clamped;
    clamped_multi += multi.last_stats().clamped;
    if (speed_bound) {
      EXPECT_LE(multi.last_stats().max_speed, *speed_bound);
    }
  }
  EXPECT_GT(clamped_multi, 0u);
  EXPECT_NEAR(static_cast<double>(clamped_multi), static_cast<double>(clamped_single), 0.02 * clamped_single + 2);
  const Gap g = run_both(comm, single, multi, initial, 0);
  if (g.root) {
    EXPECT_LT(g.x, 1e-4) << comm.size() << " ranks";
  }
  EXPECT_THROW(
      for (int k = 0; k < 60; ++k) strict.step(), SimulationError);
}

TEST(DistributedGuard, SlowsRunawayParticlesAsTheSingleRankSolvers) {
  const Communicator comm = Communicator::world();
  Scene scene = parse_scene(dam_json, "dam.json");
  scene.solver.max_speed = 0.8f;  // the collapse passes it within a few dozen steps
  const HostParticles initial = build_particles(scene);
  Context ctx(Backend::cpu);
  {
    MpsSolver single(ctx, scene, initial);
    DistributedMpsSolver multi(comm, scene, Backend::cpu, 0, 25), strict(comm, scene, Backend::cpu, 0, 25);
    expect_guarded_alike(comm, single, multi, strict, initial, 2.f);
  }
  const std::string path = std::string(FGN_SOURCE_DIR) + "/models/fgn_default.h5";
  const nn::FgnModel model = nn::load_model(path);
  FgnSolver single(ctx, scene, initial, model, path);
  DistributedFgnSolver multi(comm, scene, model, path, Backend::cpu, 0, 25),
      strict(comm, scene, model, path, Backend::cpu, 0, 25);
  expect_guarded_alike(comm, single, multi, strict, initial, std::nullopt);
}

// Each rank's step on the GPU (ranks sharing one card): the same run as the CPU's.
TEST(DistributedFgnCuda, AgreesWithTheCpuRun) {
  FGN_REQUIRE_CUDA();
  const Communicator comm = Communicator::world();
  const Scene scene = parse_scene(dam_json, "dam.json");
  const std::string path = std::string(FGN_SOURCE_DIR) + "/models/fgn_default.h5";
  const nn::FgnModel model = nn::load_model(path);
  DistributedFgnSolver cpu(comm, scene, model, path, Backend::cpu), gpu(comm, scene, model, path, Backend::cuda);
  for (int k = 0; k < 20; ++k) {
    cpu.step();
    gpu.step();
  }
  const std::vector<Particle> a = cpu.gather_fluid(), b = gpu.gather_fluid();
  ASSERT_EQ(a.size(), b.size());
  double worst = 0;
  for (std::size_t k = 0; k < a.size(); ++k) {
    ASSERT_EQ(a[k].id, b[k].id);
    worst = std::max(worst, static_cast<double>(norm(a[k].x - b[k].x)));
  }
  EXPECT_LT(worst, 1e-4);
}

// Each rank's MPS step on the GPU (ranks sharing one card): the same run as the single-process CUDA
// solver's and as the distributed CPU run's.
TEST(DistributedMpsCuda, AgreesWithTheSingleProcessAndTheCpuRuns) {
  FGN_REQUIRE_CUDA();
  const Communicator comm = Communicator::world();
  const Scene scene = parse_scene(dam_json, "dam.json");
  const HostParticles initial = build_particles(scene);
  Context ctx(Backend::cuda);
  MpsSolver single(ctx, scene, initial);
  DistributedMpsSolver gpu(comm, scene, Backend::cuda, 0, 25), cpu(comm, scene, Backend::cpu, 0, 25);
  const Gap g = run_both(comm, single, gpu, initial, 60);  // rebalanced twice on the way
  for (int k = 0; k < 60; ++k) cpu.step();
  EXPECT_TRUE(gpu.last_stats().cg_converged);
  EXPECT_EQ(gpu.last_stats().fluid, cpu.last_stats().fluid);
  const std::vector<Particle> a = cpu.gather_fluid(), b = gpu.gather_fluid();
  if (!g.root) return;
  EXPECT_GT(g.moved, 0.02);  // the front has moved
  EXPECT_LT(g.x, 1e-4) << "against the single-process CUDA solver";
  ASSERT_EQ(a.size(), b.size());
  double worst = 0;
  for (std::size_t k = 0; k < a.size(); ++k) {
    ASSERT_EQ(a[k].id, b[k].id);
    worst = std::max(worst, static_cast<double>(norm(a[k].x - b[k].x)));
  }
  EXPECT_LT(worst, 1e-4) << "against the distributed CPU run";
}
}  // namespace
}  // namespace fgn::dist

// MPI around the tests; only rank 0 prints the test log (every rank runs every test, and a failure
// on any rank fails the process, so mpirun reports it).
int main(int argc, char** argv) {
  fgn::dist::Environment mpi(argc, argv);
  ::testing::InitGoogleTest(&argc, argv);
  const fgn::dist::Communicator comm = fgn::dist::Communicator::world();
  if (comm.rank() != 0) {
    auto& listeners = ::testing::UnitTest::GetInstance()->listeners();
    delete listeners.Release(listeners.default_result_printer());
  }
  const int rc = RUN_ALL_TESTS();
  // Every rank's verdict: the run passes only when all ranks passed.
  const std::uint64_t failed = comm.sum(static_cast<std::uint64_t>(rc != 0 ? 1 : 0));
  if (comm.rank() == 0 && failed > 0) std::fprintf(stderr, "fgn_mpi_tests: %llu ranks failed\n", static_cast<unsigned long long>(failed));
  return failed > 0 ? 1 : 0;
}
