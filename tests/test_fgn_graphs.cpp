// The FGN graphs against brute force: graph 1 (advection), the close pairs (collision) and graph 2
// (pressure) hold exactly the pairs within their cutoffs, with the MPS kernel weights, consistent
// node maps and transposes; CPU and CUDA build identical graphs; graph 2 taken from a wider
// neighbour list equals graph 2 from its own search; the CPU sort primitive is a stable sort.
#include <gtest/gtest.h>

#include <algorithm>
#include <map>
#include <random>
#include <set>
#include <tuple>

#include "fgn/detail/mps_kernels.hpp"
#include "fgn/detail/primitives.hpp"
#include "fgn/fgn_graphs.hpp"
#include "fgn/neighbor_search.hpp"
#include "test_util.hpp"

namespace fgn {
namespace {

struct Cloud {
  std::vector<Vec3> x;            // boundary [0, nb), fluid after
  std::vector<ParticleKind> kind;
  std::uint32_t nb = 0;
};

// A floor of 3 layers (top wall, then wall, then dummy) under a random fluid block.
Cloud make_cloud(unsigned seed, std::size_t fluid) {
  Cloud c;
  const float l0 = 0.05f;
  for (int k = 0; k < 3; ++k)
    for (int j = 0; j < 12; ++j)
      for (int i = 0; i < 12; ++i) {
        c.x.push_back({i * l0, j * l0, -k * l0});
        c.kind.push_back(k == 2 ? ParticleKind::dummy : ParticleKind::wall);
      }
  c.nb = static_cast<std::uint32_t>(c.x.size());
  const auto f = test::random_points(fluid, {0.f, 0.f, 0.02f}, {0.55f, 0.55f, 0.3f}, seed);
  for (const Vec3& p : f) {
    c.x.push_back(p);
    c.kind.push_back(ParticleKind::fluid);
  }
  return c;
}

struct HostGraph {
  std::uint32_t nodes, centres, edges;
  std::vector<std::uint32_t> offsets, src, dst, t_offsets, t_edges, node_particle;
  std::vector<float> weight, distance;
};

HostGraph to_host(const NodeGraph& g) {
  return {g.num_nodes,          g.num_centres,          g.num_edges,           g.offsets.to_host(),
          g.src.to_host(),      g.dst.to_host(),        g.t_offsets.to_host(), g.t_edges.to_host(),
          g.node_particle.to_host(), g.weight.to_host(), g.distance.to_host()};
}

// (centre particle, source particle) pairs of a graph.
std::set<std::pair<std::uint32_t, std::uint32_t>> particle_pairs(const HostGraph& h) {
  std::set<std::pair<std::uint32_t, std::uint32_t>> s;
  for (std::uint32_t r = 0; r < h.centres; ++r)
    for (std::uint32_t e = h.offsets[r]; e < h.offsets[r + 1]; ++e) s.insert({h.node_particle[r], h.node_particle[h.src[e]]});
  return s;
}

void check_structure(const HostGraph& h) {
  ASSERT_EQ(h.offsets.size(), h.nodes + 1u);
  EXPECT_EQ(h.offsets[h.nodes], h.edges);
  for (std::uint32_t r = 0; r < h.nodes; ++r) {
    ASSERT_LE(h.offsets[r], h.offsets[r + 1]);
    if (r >= h.centres) {
      EXPECT_EQ(h.offsets[r], h.offsets[r + 1]) << "a source-only node has in-edges";
    }
    for (std::uint32_t e = h.offsets[r]; e < h.offsets[r + 1]; ++e) {
      ASSERT_EQ(h.dst[e], r);
      ASSERT_LT(h.src[e], h.nodes);
    }
  }
  // The transpose lists each edge once, under its source, in increasing edge order.
  std::vector<int> seen(h.edges, 0);
  for (std::uint32_t j = 0; j < h.nodes; ++j)
    for (std::uint32_t k = h.t_offsets[j]; k < h.t_offsets[j + 1]; ++k) {
      const std::uint32_t e = h.t_edges[k];
      ASSERT_EQ(h.src[e], j);
      if (k > h.t_offsets[j]) {
        ASSERT_LT(h.t_edges[k - 1], e);
      }
      ++seen[e];
    }
  for (int s : seen) ASSERT_EQ(s, 1);
}

struct Built {
  HostGraph adv, col, prs;
};

Built build_all(Backend b, const Cloud& c, const std::vector<Vec3>& x_star, const std::vector<std::uint8_t>& carry,
                bool with_transpose = true) {
  Context ctx(b);
  const MemorySpace sp = ctx.space();
  auto x = Buffer<Vec3>::from_host(c.x, sp);
  auto xs = Buffer<Vec3>::from_host(x_star, sp);
  auto kind = Buffer<ParticleKind>::from_host(c.kind, sp);
  auto car = Buffer<std::uint8_t>::from_host(carry, sp);
  GraphBuilder builder(ctx, make_grid({-0.2f, -0.2f, -0.2f}, {0.8f, 0.8f, 0.5f}, 0.1f));
  builder.set_boundary(ctx, Span<const Vec3>(x.data(), c.nb));
  NodeGraph g1(sp), gc(sp), g2(sp);
  for (NodeGraph* g : {&g1, &gc, &g2}) g->with_transpose = with_transpose;
  builder.build_advection(ctx, Span<const Vec3>(x.data(), x.size()), c.nb, 0.093f, g1);
  builder.build_collision(ctx, g1, Span<const Vec3>(xs.data(), xs.size()), Span<const ParticleKind>(kind.data(), kind.size()),
                          0.046f, gc);
  builder.build_pressure(ctx, Span<const Vec3>(xs.data(), xs.size()), Span<const std::uint8_t>(car.data(), car.size()),
                         0.08525f, g2);
  ctx.synchronize();
  for (const NodeGraph* g : {&g1, &gc, &g2}) {
    const nn::GraphView v = g->view();
    EXPECT_EQ(v.t_offsets == nullptr, !with_transpose);
    EXPECT_EQ(v.t_edges == nullptr, !with_transpose || g->num_edges == 0);
  }
  return {to_host(g1), to_host(gc), to_host(g2)};
}

struct Inputs {
  Cloud c;
  std::vector<Vec3> x_star;
  std::vector<std::uint8_t> carry;
};

Inputs make_inputs() {
  Inputs in{make_cloud(3, 1500), {}, {}};
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> d(-0.004f, 0.004f);
  in.x_star = in.c.x;
  for (std::size_t i = in.c.nb; i < in.x_star.size(); ++i) in.x_star[i] += Vec3{d(rng), d(rng), d(rng)};
  in.carry.resize(in.c.x.size());
  for (std::size_t i = 0; i < in.carry.size(); ++i)
    in.carry[i] = in.c.kind[i] != ParticleKind::dummy && (i % 3 != 0);
  return in;
}

TEST(FgnGraphs, GraphsHoldExactlyThePairsWithinTheirCutoffs) {
  const Inputs in = make_inputs();
  const Cloud& c = in.c;
  const Built b = build_all(Backend::cpu, c, in.x_star, in.carry);
  check_structure(b.adv);
  check_structure(b.col);
  check_structure(b.prs);

  // Graph 1: fluid centres first, then only the boundary particles some centre reaches.
  const std::uint32_t nf = static_cast<std::uint32_t>(c.x.size()) - c.nb;
  ASSERT_EQ(b.adv.centres, nf);
  for (std::uint32_t k = 0; k < nf; ++k) ASSERT_EQ(b.adv.node_particle[k], c.nb + k);
  std::set<std::pair<std::uint32_t, std::uint32_t>> expect1;
  std::set<std::uint32_t> reached;
  for (std::uint32_t i = c.nb; i < c.x.size(); ++i)
    for (std::uint32_t j = 0; j < c.x.size(); ++j)
      if (j != i && distance2(c.x[i], c.x[j]) < 0.093f * 0.093f) {
        expect1.insert({i, j});
        if (j < c.nb) reached.insert(j);
      }
  EXPECT_EQ(particle_pairs(b.adv), expect1);
  EXPECT_EQ(b.adv.nodes, nf + reached.size());
  for (std::uint32_t e = 0; e < b.adv.edges; ++e) {
    const float d = std::sqrt(distance2(c.x[b.adv.node_particle[b.adv.dst[e]]], c.x[b.adv.node_particle[b.adv.src[e]]]));
    ASSERT_NEAR(b.adv.distance[e], d, 1e-7f);
    ASSERT_FLOAT_EQ(b.adv.weight[e], mps_weight(d, 0.093f));
  }

  // Close pairs: graph 1's pairs within 0.046 m at x*, dummies left out.
  std::set<std::pair<std::uint32_t, std::uint32_t>> expectc;
  for (const auto& [i, j] : expect1)
    if (c.kind[j] != ParticleKind::dummy && distance2(in.x_star[i], in.x_star[j]) < 0.046f * 0.046f) expectc.insert({i, j});
  EXPECT_EQ(particle_pairs(b.col), expectc);
  EXPECT_FALSE(expectc.empty());

  // Graph 2: every pair of carried particles within the cutoff at x*.
  std::set<std::pair<std::uint32_t, std::uint32_t>> expect2;
  for (std::uint32_t i = 0; i < c.x.size(); ++i)
    for (std::uint32_t j = 0; j < c.x.size(); ++j)
      if (i != j && in.carry[i] && in.carry[j] && distance2(in.x_star[i], in.x_star[j]) < 0.08525f * 0.08525f)
        expect2.insert({i, j});
  EXPECT_EQ(particle_pairs(b.prs), expect2);
  EXPECT_EQ(b.prs.centres, b.prs.nodes);
}

// Graphs built for inference, without their transposes, have the same lists by destination.
void expect_same_without_transpose(Backend backend) {
  const Inputs in = make_inputs();
  const Built with = build_all(backend, in.c, in.x_star, in.carry);
  const Built without = build_all(backend, in.c, in.x_star, in.carry, false);
  for (auto [a, b] : {std::pair{&with.adv, &without.adv}, std::pair{&with.col, &without.col},
                      std::pair{&with.prs, &without.prs}}) {
    EXPECT_EQ(b->nodes, a->nodes);
    EXPECT_EQ(b->centres, a->centres);
    EXPECT_EQ(b->offsets, a->offsets);
    EXPECT_EQ(b->src, a->src);
    EXPECT_EQ(b->dst, a->dst);
    EXPECT_EQ(b->node_particle, a->node_particle);
    EXPECT_EQ(b->weight, a->weight);
    EXPECT_EQ(b->distance, a->distance);
    EXPECT_TRUE(b->t_edges.empty());
  }
}

TEST(FgnGraphs, InferenceGraphsWithoutTransposeKeepTheirLists) { expect_same_without_transpose(Backend::cpu); }

// Graph 2 over the particles [first, n) of the inputs' x*: from its own search, or from a
// neighbour list of those particles at a wider radius over all n (as the FGN step takes it from the
// number density's list, whose entries include the dummies below `first`).
HostGraph pressure_graph(Backend b, const Inputs& in, std::uint32_t first, bool from_list) {
  Context ctx(b);
  const MemorySpace sp = ctx.space();
  const auto n = static_cast<std::uint32_t>(in.x_star.size());
  auto xs = Buffer<Vec3>::from_host(in.x_star, sp);
  auto car = Buffer<std::uint8_t>::from_host(in.carry, sp);
  const GridSpec spec = make_grid({-0.2f, -0.2f, -0.2f}, {0.8f, 0.8f, 0.5f}, 0.105f);
  GraphBuilder builder(ctx, spec);
  const Span<const Vec3> x(xs.data() + first, n - first);
  const Span<const std::uint8_t> carry(car.data() + first, n - first);
  NodeGraph g2(sp);
  CellGrid grid(sp, spec);
  NeighborList list(sp);
  if (from_list) {
    grid.bin_async(ctx, Span<const Vec3>(xs.data(), n), 0);
    find_neighbors(ctx, {x, first}, 0.105f, {&grid}, list);
    builder.build_pressure(ctx, x, carry, 0.08525f, list, first, g2);
  } else {
    builder.build_pressure(ctx, x, carry, 0.08525f, g2);
  }
  ctx.synchronize();
  return to_host(g2);
}

// Each row's edges as (source, weight, distance), ordered by source.
std::vector<std::vector<std::tuple<std::uint32_t, float, float>>> rows_by_source(const HostGraph& h) {
  std::vector<std::vector<std::tuple<std::uint32_t, float, float>>> rows(h.nodes);
  for (std::uint32_t r = 0; r < h.nodes; ++r) {
    for (std::uint32_t e = h.offsets[r]; e < h.offsets[r + 1]; ++e) rows[r].emplace_back(h.src[e], h.weight[e], h.distance[e]);
    std::sort(rows[r].begin(), rows[r].end());
  }
  return rows;
}

void expect_pressure_graph_from_list(Backend backend) {
  const Inputs in = make_inputs();
  for (const std::uint32_t first : {0u, 144u, 150u}) {  // entries below `first` are not in x
    SCOPED_TRACE(::testing::Message() << "first " << first);
    const HostGraph searched = pressure_graph(Backend::cpu, in, first, false);
    const HostGraph listed = pressure_graph(backend, in, first, true);
    check_structure(searched);
    ASSERT_EQ(listed.nodes, searched.nodes);
    EXPECT_EQ(listed.edges, searched.edges);
    EXPECT_EQ(listed.node_particle, searched.node_particle);
    ASSERT_EQ(listed.offsets, searched.offsets);
    for (std::uint32_t e = 0; e < listed.edges; ++e) ASSERT_EQ(listed.dst[e], searched.dst[e]);
    const auto a = rows_by_source(listed), b = rows_by_source(searched);
    for (std::uint32_t r = 0; r < listed.nodes; ++r) {
      ASSERT_EQ(a[r].size(), b[r].size()) << r;
      for (std::size_t k = 0; k < a[r].size(); ++k) {
        ASSERT_EQ(std::get<0>(a[r][k]), std::get<0>(b[r][k])) << r;
        ASSERT_NEAR(std::get<1>(a[r][k]), std::get<1>(b[r][k]), 1e-6f) << r;
        ASSERT_NEAR(std::get<2>(a[r][k]), std::get<2>(b[r][k]), 1e-7f) << r;
      }
    }
  }
}

TEST(FgnGraphs, PressureGraphFromAWiderListEqualsItsOwnSearch) { expect_pressure_graph_from_list(Backend::cpu); }

// The CPU twin of the GPU's radix sort: the stable sort by key, for keys of one or two digit passes
// and inputs long enough for several threads.
TEST(FgnGraphs, CpuSortPairsIsTheStableSort) {
  Context ctx(Backend::cpu);
  for (const int bits : {1, 9, 16, 17, 24, 32}) {
    for (const std::size_t n : {std::size_t{1}, std::size_t{1000}, std::size_t{300000}}) {
      SCOPED_TRACE(::testing::Message() << bits << " key bits, " << n << " pairs");
      std::mt19937 rng(static_cast<unsigned>(bits * 7 + n));
      const std::uint32_t top = bits == 32 ? ~0u : (1u << bits) - 1u;
      // Few distinct keys as well as many, so that equal keys are common.
      std::uniform_int_distribution<std::uint32_t> key(0, n > 1000 ? top : std::min(top, 50u));
      std::vector<std::uint32_t> keys(n), values(n), keys_out(n), values_out(n);
      for (std::size_t i = 0; i < n; ++i) {
        keys[i] = key(rng);
        values[i] = static_cast<std::uint32_t>(i);
      }
      detail::sort_pairs(ctx, keys.data(), keys_out.data(), values.data(), values_out.data(), n, bits);
      std::vector<std::uint32_t> order(values);
      std::stable_sort(order.begin(), order.end(), [&](std::uint32_t a, std::uint32_t b) { return keys[a] < keys[b]; });
      EXPECT_EQ(values_out, order);
      for (std::size_t i = 0; i < n; ++i) ASSERT_EQ(keys_out[i], keys[order[i]]) << i;
    }
  }
}

TEST(FgnGraphsCuda, IdenticalToCpu) {
  FGN_REQUIRE_CUDA();
  const Inputs in = make_inputs();
  const Built c = build_all(Backend::cpu, in.c, in.x_star, in.carry);
  const Built g = build_all(Backend::cuda, in.c, in.x_star, in.carry);
  for (auto [hc, hg] : {std::pair{&c.adv, &g.adv}, std::pair{&c.col, &g.col}, std::pair{&c.prs, &g.prs}}) {
    EXPECT_EQ(hg->nodes, hc->nodes);
    EXPECT_EQ(hg->offsets, hc->offsets);
    EXPECT_EQ(hg->src, hc->src);
    EXPECT_EQ(hg->t_edges, hc->t_edges);
    EXPECT_EQ(hg->node_particle, hc->node_particle);
    ASSERT_EQ(hg->weight.size(), hc->weight.size());
    for (std::size_t e = 0; e < hc->weight.size(); ++e) ASSERT_NEAR(hg->weight[e], hc->weight[e], 1e-5f);
  }
}

TEST(FgnGraphsCuda, PressureGraphFromAWiderListEqualsTheCpuSearch) {
  FGN_REQUIRE_CUDA();
  expect_pressure_graph_from_list(Backend::cuda);
}

TEST(FgnGraphsCuda, InferenceGraphsWithoutTransposeKeepTheirLists) {
  FGN_REQUIRE_CUDA();
  expect_same_without_transpose(Backend::cuda);
}

}  // namespace
}  // namespace fgn
