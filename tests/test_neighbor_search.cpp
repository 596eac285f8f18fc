// Neighbour search: against an O(N²) brute force (exact equality of neighbour sets), the CPU list
// against the shared walk with every instruction set and CPU against CUDA (identical lists, entry for
// entry), and the edge cases of the grid.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>

#include "cpu_isa.hpp"
#include "fgn/context.hpp"
#include "fgn/detail/neighbor_search_impl.hpp"
#include "fgn/error.hpp"
#include "fgn/neighbor_search.hpp"
#include "test_util.hpp"

namespace fgn {
namespace {

using Rows = std::vector<std::vector<std::uint32_t>>;

// The predicate of the search, evaluated on every pair. `sets` are (points, index offset) pairs.
Rows brute_force(const std::vector<Vec3>& queries, std::uint32_t q_offset,
                 const std::vector<std::pair<const std::vector<Vec3>*, std::uint32_t>>& sets, float radius) {
  const float r2 = radius * radius;
  Rows rows(queries.size());
  for (std::size_t i = 0; i < queries.size(); ++i) {
    const std::uint32_t self = q_offset == no_index ? no_index : q_offset + static_cast<std::uint32_t>(i);
    for (const auto& [pts, off] : sets)
      for (std::size_t j = 0; j < pts->size(); ++j) {
        const std::uint32_t gj = off + static_cast<std::uint32_t>(j);
        if (gj != self && distance2((*pts)[j], queries[i]) < r2) rows[i].push_back(gj);
      }
  }
  test::sort_rows(rows);
  return rows;
}

struct Box {
  Vec3 lo, hi;
};
Box bounds_of(const std::vector<Vec3>& p) {
  Box b{{1e30f, 1e30f, 1e30f}, {-1e30f, -1e30f, -1e30f}};
  for (const auto& x : p) {
    b.lo = {std::min(b.lo.x, x.x), std::min(b.lo.y, x.y), std::min(b.lo.z, x.z)};
    b.hi = {std::max(b.hi.x, x.x), std::max(b.hi.y, x.y), std::max(b.hi.z, x.z)};
  }
  return b;
}

// Self-query of one point set on the given backend; returns the rows as built (not sorted).
// `single_pass` picks the GPU's list build (NeighborList::set_single_pass).
Rows self_neighbors(Backend backend, const std::vector<Vec3>& pts, float radius, const GridSpec& spec,
                    bool single_pass = true, NeighborList::GpuWalk walk = NeighborList::GpuWalk::by_size) {
  Context ctx(backend);
  auto dev = Buffer<Vec3>::from_host(pts, ctx.space());
  CellGrid grid(ctx.space(), spec);
  grid.bin_async(ctx, dev.view(), 0);
  NeighborList list(ctx.space());
  list.set_single_pass(single_pass);
  list.set_gpu_walk(walk);
  find_neighbors(ctx, {dev.view(), 0}, radius, {&grid}, list);
  return list.rows_to_host();
}

TEST(NeighborSearch, MakeGridCoversBoxAndSupportsRadius) {
  const GridSpec g = make_grid({-1.f, 0.f, 2.f}, {1.f, 0.5f, 2.f}, 0.1f);
  EXPECT_TRUE(g.supports_radius(0.1f));
  EXPECT_FALSE(g.supports_radius(0.1001f));
  EXPECT_EQ(g.dims[0], 20);  // floor(2 / (0.1 (1 + 1e-5))) + 1
  EXPECT_EQ(g.dims[2], 1);
  EXPECT_GE(g.cell_size, 0.1);
}

TEST(NeighborSearch, MakeGridBoundsCellCount) {
  // A runaway point far away would need 1e12 cells at this radius: cells grow instead.
  const GridSpec g = make_grid({0.f, 0.f, 0.f}, {1e4f, 1e4f, 1e4f}, 0.1f, 1u << 20);
  EXPECT_LE(g.num_cells(), std::size_t{1} << 20);
  EXPECT_TRUE(g.supports_radius(0.1f));
}

TEST(NeighborSearch, MakeGridRejectsBadRadius) {
  EXPECT_THROW(make_grid({0, 0, 0}, {1, 1, 1}, 0.f), Error);
  EXPECT_THROW(make_grid({0, 0, 0}, {1, 1, 1}, -1.f), Error);
  EXPECT_THROW(make_grid({0, 0, 0}, {1, 1, 1}, std::numeric_limits<float>::quiet_NaN()), Error);
}

class NeighborSearchCpu : public ::testing::TestWithParam<float> {};

TEST_P(NeighborSearchCpu, RandomPointsMatchBruteForce) {
  const float radius = GetParam();
  // Negative coordinates included.
  const auto pts = test::random_points(3000, {-0.7f, -0.3f, -1.1f}, {0.6f, 0.4f, 0.2f}, 7);
  const Box b = bounds_of(pts);
  const Rows expect = brute_force(pts, 0, {{&pts, 0}}, radius);
  Rows got = self_neighbors(Backend::cpu, pts, radius, make_grid(b.lo, b.hi, radius));
  test::sort_rows(got);
  EXPECT_EQ(got, expect);
  std::size_t total = 0;
  for (const auto& r : expect) total += r.size();
  EXPECT_GT(total, 200u);  // the case is not vacuous
}

INSTANTIATE_TEST_SUITE_P(Radii, NeighborSearchCpu, ::testing::Values(0.02f, 0.05f, 0.105f, 0.155f, 0.4f));

TEST(NeighborSearch, LatticeOnCellFacesMatchesBruteForce) {
  // Spacing equal to the cell size puts every point exactly on a cell face, and with radius = 2.1 l0
  // many pairs sit at distances close to the radius.
  const float l0 = 0.05f;
  auto pts = test::lattice_points(12, 9, 7, l0, {-0.3f, -0.2f, -0.1f});
  const Box b = bounds_of(pts);
  for (float radius : {l0 * 2.1f, l0 * 1.0f, l0 * 3.1f, l0 * 0.92f}) {
    const GridSpec spec = make_grid(b.lo, b.hi, radius);
    Rows got = self_neighbors(Backend::cpu, pts, radius, spec);
    test::sort_rows(got);
    EXPECT_EQ(got, brute_force(pts, 0, {{&pts, 0}}, radius)) << "radius " << radius;
  }
}

TEST(NeighborSearch, LatticeCountsAreThePhysicalOnes) {
  // On a cubic lattice an interior point has 32 neighbours within 2.1 l0 and 122 within 3.1 l0.
  const float l0 = 0.05f;
  auto pts = test::lattice_points(9, 9, 9, l0);
  const Box b = bounds_of(pts);
  const std::size_t centre = (4 * 9 + 4) * 9 + 4;
  EXPECT_EQ(self_neighbors(Backend::cpu, pts, 2.1f * l0, make_grid(b.lo, b.hi, 2.1f * l0))[centre].size(), 32u);
  EXPECT_EQ(self_neighbors(Backend::cpu, pts, 3.1f * l0, make_grid(b.lo, b.hi, 3.1f * l0))[centre].size(), 122u);
}

TEST(NeighborSearch, PointsOutsideTheGridAreFound) {
  // The grid covers only the middle of the cloud; points beyond it are clamped into edge cells.
  const auto pts = test::random_points(2000, {-1.f, -1.f, -1.f}, {1.f, 1.f, 1.f}, 11);
  const float radius = 0.15f;
  const GridSpec spec = make_grid({-0.3f, -0.3f, -0.3f}, {0.3f, 0.3f, 0.3f}, radius);
  Rows got = self_neighbors(Backend::cpu, pts, radius, spec);
  test::sort_rows(got);
  EXPECT_EQ(got, brute_force(pts, 0, {{&pts, 0}}, radius));
}

TEST(NeighborSearch, SingleEmptyAndCoincidentPoints) {
  const GridSpec spec = make_grid({0, 0, 0}, {1, 1, 1}, 0.1f);
  EXPECT_EQ(self_neighbors(Backend::cpu, {}, 0.1f, spec).size(), 0u);
  const Rows one = self_neighbors(Backend::cpu, {{0.5f, 0.5f, 0.5f}}, 0.1f, spec);
  ASSERT_EQ(one.size(), 1u);
  EXPECT_TRUE(one[0].empty());
  // Two particles at the same place are neighbours of each other (distance 0 < r), never of themselves.
  Rows two = self_neighbors(Backend::cpu, {{0.2f, 0.2f, 0.2f}, {0.2f, 0.2f, 0.2f}}, 0.1f, spec);
  EXPECT_EQ(two, (Rows{{1}, {0}}));
}

TEST(NeighborSearch, NonFinitePositionsHaveNoNeighbours) {
  const float nan = std::numeric_limits<float>::quiet_NaN();
  std::vector<Vec3> pts{{0.1f, 0.1f, 0.1f}, {nan, 0.1f, 0.1f}, {0.12f, 0.1f, 0.1f}, {1e30f, -1e30f, 0.f}};
  Rows got = self_neighbors(Backend::cpu, pts, 0.1f, make_grid({0, 0, 0}, {1, 1, 1}, 0.1f));
  EXPECT_EQ(got, (Rows{{2}, {}, {0}, {}}));
}

TEST(NeighborSearch, RadiusLargerThanCellIsAnError) {
  Context ctx(Backend::cpu);
  const std::vector<Vec3> pts{{0, 0, 0}};
  auto buf = Buffer<Vec3>::from_host(pts, ctx.space());
  CellGrid grid(ctx.space(), make_grid({0, 0, 0}, {1, 1, 1}, 0.1f));
  grid.bin_async(ctx, buf.view(), 0);
  NeighborList list(ctx.space());
  EXPECT_THROW(find_neighbors(ctx, {buf.view(), 0}, 0.2f, {&grid}, list), Error);
}

// Fluid queried against a static boundary grid and a moving fluid grid, with the index layout of a
// ParticleSet (boundary first, fluid after); then a second, smaller radius on the same grids.
Rows two_set_query(Backend backend, const std::vector<Vec3>& boundary, const std::vector<Vec3>& fluid, float radius,
                   const GridSpec& spec, bool single_pass = true) {
  Context ctx(backend);
  auto b = Buffer<Vec3>::from_host(boundary, ctx.space());
  auto f = Buffer<Vec3>::from_host(fluid, ctx.space());
  CellGrid gb(ctx.space(), spec), gf(ctx.space(), spec);
  const auto nb = static_cast<std::uint32_t>(boundary.size());
  gb.bin_async(ctx, b.view(), 0);
  gf.bin_async(ctx, f.view(), nb);
  NeighborList list(ctx.space());
  list.set_single_pass(single_pass);
  find_neighbors(ctx, {f.view(), nb}, radius, {&gb, &gf}, list);
  return list.rows_to_host();
}

TEST(NeighborSearch, SeveralSetsAndRadii) {
  const auto boundary = test::lattice_points(20, 20, 2, 0.05f, {0.f, 0.f, -0.05f});
  const auto fluid = test::random_points(1500, {0.f, 0.f, 0.f}, {0.95f, 0.95f, 0.4f}, 3);
  std::vector<Vec3> all = boundary;
  all.insert(all.end(), fluid.begin(), fluid.end());
  const Box b = bounds_of(all);
  const GridSpec spec = make_grid(b.lo, b.hi, 0.155f);
  const auto nb = static_cast<std::uint32_t>(boundary.size());
  for (float radius : {0.155f, 0.105f}) {
    Rows got = two_set_query(Backend::cpu, boundary, fluid, radius, spec);
    test::sort_rows(got);
    EXPECT_EQ(got, brute_force(fluid, nb, {{&boundary, 0}, {&fluid, nb}}, radius)) << "radius " << radius;
  }
}

TEST(NeighborSearch, QueriesAgainstAnotherSet) {
  const auto data = test::random_points(800, {0, 0, 0}, {1, 1, 1}, 5);
  const auto queries = test::random_points(300, {-0.1f, -0.1f, -0.1f}, {1.1f, 1.1f, 1.1f}, 6);
  Context ctx(Backend::cpu);
  auto d = Buffer<Vec3>::from_host(data, ctx.space());
  auto q = Buffer<Vec3>::from_host(queries, ctx.space());
  CellGrid grid(ctx.space(), make_grid({0, 0, 0}, {1, 1, 1}, 0.12f));
  grid.bin_async(ctx, d.view(), 0);
  NeighborList list(ctx.space());
  find_neighbors(ctx, {q.view(), no_index}, 0.12f, {&grid}, list);
  Rows got = list.rows_to_host();
  test::sort_rows(got);
  EXPECT_EQ(got, brute_force(queries, no_index, {{&data, 0}}, 0.12f));
}

TEST(NeighborSearch, BinningIsAStablePermutationByCell) {
  const auto pts = test::random_points(1000, {0, 0, 0}, {1, 1, 1}, 9);
  Context ctx(Backend::cpu);
  auto d = Buffer<Vec3>::from_host(pts, ctx.space());
  const GridSpec spec = make_grid({0, 0, 0}, {1, 1, 1}, 0.1f);
  CellGrid grid(ctx.space(), spec);
  grid.bin_async(ctx, d.view(), 0);
  const auto order = grid.sorted_order();
  std::vector<bool> seen(pts.size(), false);
  std::uint32_t prev_key = 0;
  for (std::size_t k = 0; k < order.size(); ++k) {
    ASSERT_LT(order[k], pts.size());
    ASSERT_FALSE(seen[order[k]]);
    seen[order[k]] = true;
    const std::uint32_t key = detail::cell_index(spec, detail::cell_of(spec, pts[order[k]]));
    ASSERT_GE(key, prev_key);
    if (k > 0 && key == prev_key) {
      ASSERT_GT(order[k], order[k - 1]);  // stable within a cell
    }
    prev_key = key;
  }
}

// ---- CUDA against CPU -----------------------------------------------------------------------------
// Every list test runs both GPU builds, the one-pass (default) and the three-pass.

constexpr bool gpu_builds[] = {true, false};
const char* build_name(bool single_pass) { return single_pass ? "one pass" : "three passes"; }

TEST(NeighborSearchCuda, IdenticalToCpuOnRandomPoints) {
  FGN_REQUIRE_CUDA();
  const auto pts = test::random_points(20000, {-1.f, -0.5f, -0.2f}, {1.f, 0.5f, 0.8f}, 21);
  const Box b = bounds_of(pts);
  for (float radius : {0.03f, 0.06f}) {
    const GridSpec spec = make_grid(b.lo, b.hi, radius);
    const Rows cpu = self_neighbors(Backend::cpu, pts, radius, spec);
    for (bool one : gpu_builds)  // same order, not only the same sets
      EXPECT_EQ(self_neighbors(Backend::cuda, pts, radius, spec, one), cpu)
          << "radius " << radius << ", " << build_name(one);
  }
}

// A query set large enough for the thread-per-query walk (detail::thread_walk_min_queries; built in
// three passes whichever build is asked for), searched into a fresh list (grown and filled again),
// alone and against a second set.
TEST(NeighborSearchCuda, LargeQuerySetsMatchCpu) {
  FGN_REQUIRE_CUDA();
  const auto pts = test::random_points(detail::thread_walk_min_queries + 5000, {0, 0, 0}, {1, 1, 1}, 23);
  const float radius = 0.03f;  // about 30 neighbours a point
  const GridSpec spec = make_grid({0, 0, 0}, {1, 1, 1}, radius);
  const Rows cpu = self_neighbors(Backend::cpu, pts, radius, spec);
  const auto boundary = test::random_points(40000, {0, 0, 0}, {1, 1, 0.1f}, 24);
  const Rows cpu_two = two_set_query(Backend::cpu, boundary, pts, radius, spec);
  for (bool one : gpu_builds) {
    EXPECT_EQ(self_neighbors(Backend::cuda, pts, radius, spec, one), cpu) << build_name(one);
    EXPECT_EQ(two_set_query(Backend::cuda, boundary, pts, radius, spec, one), cpu_two) << build_name(one);
  }
}

// Either walk fixed, whatever the size: a warp per query on a set past thread_walk_min_queries, a
// thread per query on small sets (one pass asked: three passes then), and each on a crowded set and
// on a single query.
TEST(NeighborSearchCuda, BothWalksMatchCpuAtAnySize) {
  FGN_REQUIRE_CUDA();
  using Walk = NeighborList::GpuWalk;
  const float radius = 0.03f;
  const GridSpec spec = make_grid({0, 0, 0}, {1, 1, 1}, radius);
  const auto large = test::random_points(detail::thread_walk_min_queries + 3000, {0, 0, 0}, {1, 1, 1}, 25);
  const auto small = test::random_points(5000, {0, 0, 0}, {1, 1, 1}, 26);
  const auto crowded = test::random_points(4000, {0.4f, 0.4f, 0.4f}, {0.46f, 0.46f, 0.46f}, 27);
  const std::vector<Vec3> one{{0.5f, 0.5f, 0.5f}};
  for (const auto* pts : {&large, &small, &crowded, &one}) {
    const Rows cpu = self_neighbors(Backend::cpu, *pts, radius, spec);
    for (const Walk walk : {Walk::warp, Walk::thread})
      for (bool one_pass : gpu_builds)
        EXPECT_EQ(self_neighbors(Backend::cuda, *pts, radius, spec, one_pass, walk), cpu)
            << pts->size() << " points, " << (walk == Walk::warp ? "warp" : "thread") << " walk, "
            << build_name(one_pass);
  }
}

TEST(NeighborSearchCuda, IdenticalToCpuOnLatticeFacesAndOutsideTheGrid) {
  FGN_REQUIRE_CUDA();
  const float l0 = 0.05f;
  const auto pts = test::lattice_points(30, 20, 15, l0, {-0.5f, -0.5f, -0.05f});
  const Box b = bounds_of(pts);
  for (bool one : gpu_builds) {
    SCOPED_TRACE(build_name(one));
    for (float radius : {2.1f * l0, 3.1f * l0}) {
      const GridSpec full = make_grid(b.lo, b.hi, radius);
      EXPECT_EQ(self_neighbors(Backend::cuda, pts, radius, full, one), self_neighbors(Backend::cpu, pts, radius, full));
      const GridSpec part = make_grid({0.f, 0.f, 0.f}, {0.3f, 0.2f, 0.2f}, radius);
      Rows gpu = self_neighbors(Backend::cuda, pts, radius, part, one);
      EXPECT_EQ(gpu, self_neighbors(Backend::cpu, pts, radius, part));
      test::sort_rows(gpu);
      EXPECT_EQ(gpu, brute_force(pts, 0, {{&pts, 0}}, radius));
    }
  }
}

// Cells of more than 64 points, beyond the one-pass build's hit masks: a dense cluster in a few
// cells (and points far out, in the grid's border cells), so most lanes walk their cell again.
TEST(NeighborSearchCuda, CrowdedCellsMatchCpu) {
  FGN_REQUIRE_CUDA();
  auto pts = test::random_points(3000, {0.4f, 0.4f, 0.4f}, {0.6f, 0.6f, 0.6f}, 8);
  const auto sparse = test::random_points(500, {-2.f, -2.f, -2.f}, {3.f, 3.f, 3.f}, 9);
  pts.insert(pts.end(), sparse.begin(), sparse.end());
  const GridSpec spec = make_grid({0, 0, 0}, {1, 1, 1}, 0.12f);
  const Rows cpu = self_neighbors(Backend::cpu, pts, 0.12f, spec);
  Rows sorted = cpu;
  test::sort_rows(sorted);
  ASSERT_EQ(sorted, brute_force(pts, 0, {{&pts, 0}}, 0.12f));
  for (bool one : gpu_builds) EXPECT_EQ(self_neighbors(Backend::cuda, pts, 0.12f, spec, one), cpu) << build_name(one);
}

TEST(NeighborSearchCuda, SeveralSetsMatchCpu) {
  FGN_REQUIRE_CUDA();
  const auto boundary = test::lattice_points(40, 30, 3, 0.05f, {0.f, 0.f, -0.1f});
  const auto fluid = test::random_points(5000, {0.f, 0.f, 0.f}, {1.95f, 1.45f, 0.5f}, 4);
  std::vector<Vec3> all = boundary;
  all.insert(all.end(), fluid.begin(), fluid.end());
  const Box b = bounds_of(all);
  const GridSpec spec = make_grid(b.lo, b.hi, 0.155f);
  for (bool one : gpu_builds)
    for (float radius : {0.155f, 0.105f})
      EXPECT_EQ(two_set_query(Backend::cuda, boundary, fluid, radius, spec, one),
                two_set_query(Backend::cpu, boundary, fluid, radius, spec))
          << "radius " << radius << ", " << build_name(one);
}

TEST(NeighborSearchCuda, EdgeCases) {
  FGN_REQUIRE_CUDA();
  const GridSpec spec = make_grid({0, 0, 0}, {1, 1, 1}, 0.1f);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  std::vector<Vec3> pts{{0.1f, 0.1f, 0.1f}, {nan, 0.1f, 0.1f}, {0.12f, 0.1f, 0.1f}, {1e30f, -1e30f, 0.f}};
  for (bool one : gpu_builds) {
    SCOPED_TRACE(build_name(one));
    EXPECT_EQ(self_neighbors(Backend::cuda, {}, 0.1f, spec, one).size(), 0u);
    EXPECT_EQ(self_neighbors(Backend::cuda, {{0.5f, 0.5f, 0.5f}}, 0.1f, spec, one), (Rows{{}}));
    EXPECT_EQ(self_neighbors(Backend::cuda, pts, 0.1f, spec, one), (Rows{{2}, {}, {0}, {}}));
  }
}

// Both GPU sorts (by counting and by radix sort) give the CPU's permutation, cell starts and sorted
// points: random points, a crowded cluster with points far outside the grid (cells of hundreds of
// points), a non-finite point, one point and none.
TEST(NeighborSearchCuda, BinningMatchesCpu) {
  FGN_REQUIRE_CUDA();
  struct Case {
    const char* name;
    std::vector<Vec3> pts;
  };
  auto crowded = test::random_points(3000, {0.4f, 0.4f, 0.4f}, {0.6f, 0.6f, 0.6f}, 8);
  const auto sparse = test::random_points(500, {-2.f, -2.f, -2.f}, {3.f, 3.f, 3.f}, 9);
  crowded.insert(crowded.end(), sparse.begin(), sparse.end());
  crowded.push_back({std::numeric_limits<float>::quiet_NaN(), 0.5f, 0.5f});
  const std::vector<Case> cases{{"random", test::random_points(50000, {0, 0, 0}, {2, 1, 1}, 12)},
                                {"crowded", crowded},
                                {"one point", {{0.3f, 0.2f, 0.1f}}},
                                {"none", {}}};
  const GridSpec spec = make_grid({0, 0, 0}, {2, 1, 1}, 0.07f);
  using Sort = CellGrid::GpuSort;
  for (const Case& c : cases) {
    SCOPED_TRACE(c.name);
    const std::size_t n = c.pts.size();
    std::vector<std::uint32_t> order[3], begin[3];
    std::vector<Float4> sorted[3];
    const Sort sorts[3] = {Sort::counting, Sort::counting, Sort::radix};  // [0]: the CPU
    for (int b = 0; b < 3; ++b) {
      Context ctx(b == 0 ? Backend::cpu : Backend::cuda);
      auto d = Buffer<Vec3>::from_host(c.pts, ctx.space());
      CellGrid grid(ctx.space(), spec);
      grid.set_gpu_sort(sorts[b]);
      grid.bin_async(ctx, d.view(), 5);
      ctx.synchronize();
      order[b].resize(n);
      detail::copy_bytes(order[b].data(), MemorySpace::host, grid.sorted_order().data(), ctx.space(), n * 4);
      begin[b].resize(spec.num_cells() + 1);
      detail::copy_bytes(begin[b].data(), MemorySpace::host, grid.cell_begin().data(), ctx.space(), begin[b].size() * 4);
      sorted[b].resize(n);
      detail::copy_bytes(sorted[b].data(), MemorySpace::host, grid.view().points, ctx.space(), n * sizeof(Float4));
    }
    for (int b = 1; b < 3; ++b) {
      SCOPED_TRACE(b == 1 ? "by counting" : "by radix sort");
      EXPECT_EQ(order[b], order[0]);
      EXPECT_EQ(begin[b], begin[0]);
      ASSERT_EQ(sorted[b].size(), n);
      for (std::size_t k = 0; k < n; ++k)
        ASSERT_EQ(std::memcmp(&sorted[b][k], &sorted[0][k], sizeof(Float4)), 0) << "sorted point " << k;
    }
  }
}

}  // namespace
}  // namespace fgn

namespace fgn {
namespace {

TEST(NeighborSearch, AsyncSearchOnTheCpuIsCompleteAtOnce) {
  const auto pts = test::random_points(500, {0, 0, 0}, {1, 1, 1}, 2);
  Context ctx(Backend::cpu);
  auto d = Buffer<Vec3>::from_host(pts, ctx.space());
  CellGrid grid(ctx.space(), make_grid({0, 0, 0}, {1, 1, 1}, 0.1f));
  grid.bin_async(ctx, d.view(), 0);
  NeighborList list(ctx.space());
  find_neighbors_async(ctx, {d.view(), 0}, 0.1f, {&grid}, list);
  EXPECT_TRUE(resolve(ctx, list));
  Rows got = list.rows_to_host();
  test::sort_rows(got);
  EXPECT_EQ(got, brute_force(pts, 0, {{&pts, 0}}, 0.1f));
}

TEST(NeighborSearchCuda, AsyncSearchGrowsAndRefills) {
  FGN_REQUIRE_CUDA();
  const auto pts = test::random_points(8000, {0, 0, 0}, {1, 1, 1}, 3);
  for (bool one : gpu_builds) {
    SCOPED_TRACE(build_name(one));
    Context ctx(Backend::cuda);
    auto d = Buffer<Vec3>::from_host(pts, ctx.space());
    CellGrid grid(ctx.space(), make_grid({0, 0, 0}, {1, 1, 1}, 0.08f));
    grid.bin_async(ctx, d.view(), 0);
    NeighborList list(ctx.space());
    list.set_single_pass(one);
    find_neighbors_async(ctx, {d.view(), 0}, 0.08f, {&grid}, list);
    EXPECT_THROW(list.set_single_pass(!one), Error);  // the refill needs the pending build's scratch
    EXPECT_FALSE(resolve(ctx, list));  // an empty list cannot hold the entries: grown and filled again
    const Rows first = list.rows_to_host();
    find_neighbors_async(ctx, {d.view(), 0}, 0.08f, {&grid}, list);
    EXPECT_TRUE(resolve(ctx, list));  // now it fits
    EXPECT_EQ(list.rows_to_host(), first);
    EXPECT_EQ(first, self_neighbors(Backend::cpu, pts, 0.08f, grid.spec()));
  }
}

// A list searched for other points (no self) through both builds, with the partly filled list of a
// capacity too small for some rows grown and built again.
TEST(NeighborSearchCuda, QueriesAgainstAnotherSetMatchCpu) {
  FGN_REQUIRE_CUDA();
  const auto data = test::random_points(6000, {0, 0, 0}, {1, 1, 1}, 5);
  const auto queries = test::random_points(3000, {-0.1f, -0.1f, -0.1f}, {1.1f, 1.1f, 1.1f}, 6);
  const GridSpec spec = make_grid({0, 0, 0}, {1, 1, 1}, 0.09f);
  const Rows expected = brute_force(queries, no_index, {{&data, 3}}, 0.09f);
  for (bool one : gpu_builds) {
    SCOPED_TRACE(build_name(one));
    Context ctx(Backend::cuda);
    auto d = Buffer<Vec3>::from_host(data, ctx.space());
    auto q = Buffer<Vec3>::from_host(queries, ctx.space());
    CellGrid grid(ctx.space(), spec);
    grid.bin_async(ctx, d.view(), 3);
    NeighborList list(ctx.space());
    list.set_single_pass(one);
    // A first search of a few queries sizes the list below what all of them need.
    find_neighbors(ctx, {q.view().subspan(0, 100), no_index}, 0.09f, {&grid}, list);
    const std::size_t small = list.capacity();
    find_neighbors_async(ctx, {q.view(), no_index}, 0.09f, {&grid}, list);
    EXPECT_FALSE(resolve(ctx, list));
    EXPECT_GT(list.capacity(), small);
    Rows got = list.rows_to_host();
    test::sort_rows(got);
    EXPECT_EQ(got, expected);
  }
}

class NeighborSearchCudaGraph : public ::testing::TestWithParam<bool> {};

TEST_P(NeighborSearchCudaGraph, ReplayEqualsDirectSearch) {
  FGN_REQUIRE_CUDA();
  const auto a = test::random_points(6000, {0, 0, 0}, {1, 1, 1}, 4);
  const auto b = test::random_points(6000, {0, 0, 0}, {1, 1, 1}, 5);
  Context ctx(Backend::cuda);
  auto d = Buffer<Vec3>::from_host(a, ctx.space());
  const GridSpec spec = make_grid({0, 0, 0}, {1, 1, 1}, 0.07f);
  CellGrid grid(ctx.space(), spec);
  NeighborList list(ctx.space());
  list.set_single_pass(GetParam());
  auto rebuild = [&] {
    grid.bin_async(ctx, d.view(), 0);
    find_neighbors_async(ctx, {d.view(), 0}, 0.07f, {&grid}, list);
  };
  ctx.run_graph(1, rebuild);  // direct run: sizes everything
  resolve(ctx, list);
  for (int round = 0; round < 3; ++round) {  // capture, then replays, on changing positions
    d.copy_from_host((round % 2 ? a : b).data(), a.size());
    ctx.run_graph(1, rebuild);
    const bool fitted = resolve(ctx, list);
    EXPECT_TRUE(fitted) << "round " << round;  // the same point count fits the grown list (25% headroom)
    EXPECT_EQ(list.rows_to_host(), self_neighbors(Backend::cpu, round % 2 ? a : b, 0.07f, spec)) << "round " << round;
  }
}
INSTANTIATE_TEST_SUITE_P(Builds, NeighborSearchCudaGraph, ::testing::Values(true, false),
                         [](const ::testing::TestParamInfo<bool>& i) { return i.param ? "OnePass" : "ThreePasses"; });

}  // namespace
}  // namespace fgn

namespace fgn {
namespace {

// The GPU walks the 27 stencil cells one lane each; visiting them in lane order must give the CPU
// walk's entries in the CPU walk's order (also at the grid's edges and for points outside it).
TEST(NeighborSearch, StencilCellWalkEqualsTheRowWalk) {
  const auto pts = test::random_points(3000, {-0.2f, -0.2f, -0.2f}, {1.2f, 1.2f, 1.2f}, 8);
  Context ctx(Backend::cpu);
  auto d = Buffer<Vec3>::from_host(pts, ctx.space());
  CellGrid grid(ctx.space(), make_grid({0, 0, 0}, {1, 1, 1}, 0.1f));
  grid.bin_async(ctx, d.view(), 0);
  const detail::GridView g = grid.view();
  const float r2 = 0.1f * 0.1f;
  for (std::size_t i = 0; i < pts.size(); i += 7) {
    std::vector<std::uint32_t> rows, cells;
    detail::for_each_neighbor(g, pts[i], static_cast<std::uint32_t>(i), r2,
                              [&](std::uint32_t j, const Float4&) { rows.push_back(j); });
    const detail::Int3 c = detail::cell_of(g.spec, pts[i]);
    for (int k = 0; k < 27; ++k)
      detail::for_each_neighbor_in_stencil_cell(g, c, k, pts[i], static_cast<std::uint32_t>(i), r2,
                                                [&](std::uint32_t j, const Float4&) { cells.push_back(j); });
    ASSERT_EQ(cells, rows) << "point " << i;
  }
}

}  // namespace
}  // namespace fgn

namespace fgn {
namespace {

// The CPU list, built with every instruction set its walk is compiled for, holds exactly the shared
// walk's entries in the shared walk's order (so the CUDA list, built by that walk, is the same): two
// grids, points outside the grid, coincident and non-finite points, enough queries for several
// threads and rows that end at any offset within a vector.
TEST(NeighborSearch, CpuListIsTheSharedWalkWithEveryInstructionSet) {
  auto pts = test::random_points(20000, {-0.2f, -0.2f, -0.2f}, {1.2f, 1.2f, 1.2f}, 12);
  pts[5] = pts[4];
  pts[9] = {std::numeric_limits<float>::quiet_NaN(), 0.5f, 0.5f};
  pts[7009] = {0.5f, std::numeric_limits<float>::infinity(), 0.5f};
  const std::vector<Vec3> first(pts.begin(), pts.begin() + 7000), second(pts.begin() + 7000, pts.end());
  Context ctx(Backend::cpu);
  auto a = Buffer<Vec3>::from_host(first, ctx.space()), b = Buffer<Vec3>::from_host(second, ctx.space());
  const float radius = 0.07f;
  const GridSpec spec = make_grid({0, 0, 0}, {1, 1, 1}, 0.1f);
  CellGrid ga(ctx.space(), spec), gb(ctx.space(), spec);
  ga.bin_async(ctx, a.view(), 0);
  gb.bin_async(ctx, b.view(), 7000);
  detail::GridSetView set;
  set.grids[set.count++] = ga.view();
  set.grids[set.count++] = gb.view();
  Rows expect(second.size());
  for (std::size_t i = 0; i < second.size(); ++i)
    detail::for_each_neighbor(set, second[i], static_cast<std::uint32_t>(7000 + i), radius * radius,
                              [&](std::uint32_t j, const Float4&) { expect[i].push_back(j); });
  std::size_t total = 0;
  for (const auto& r : expect) total += r.size();
  EXPECT_GT(total, 50000u);
  const detail::cpu::Isa best = detail::cpu::best_isa();
  for (int isa = 0; isa <= static_cast<int>(best); ++isa) {
    detail::cpu::cap_isa(static_cast<detail::cpu::Isa>(isa));
    NeighborList list(ctx.space());
    for (int run = 0; run < 2; ++run) {  // the second search reuses the list's memory
      find_neighbors(ctx, {b.view(), 7000}, radius, {&ga, &gb}, list);
      EXPECT_EQ(list.rows_to_host(), expect) << to_string(static_cast<detail::cpu::Isa>(isa)) << ", run " << run;
      EXPECT_EQ(list.num_entries(), total);
    }
  }
  detail::cpu::cap_isa(best);
}

}  // namespace
}  // namespace fgn
