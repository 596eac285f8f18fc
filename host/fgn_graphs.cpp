#include "fgn/fgn_graphs.hpp"

#include "fgn/detail/fgn_graph_ops.hpp"
#include "fgn/detail/parallel.hpp"
#include "fgn/detail/primitives.hpp"
#include "fgn/error.hpp"
#include "fgn/nn/ops.hpp"

FGN_DECLARE_CUDA_FOR_ENTRIES(fgn::detail::graph::MarkUsedOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::graph::AdvectionNodesOp)
FGN_DECLARE_CUDA_FOR_ENTRIES(fgn::detail::graph::AdvectionEdgesOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::graph::FillOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::graph::IotaOp)
FGN_DECLARE_CUDA_FILTER_ROWS(fgn::detail::graph::ClosePairsOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::graph::CarriedNodesOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::graph::FlagToCountOp)
FGN_DECLARE_CUDA_FOR_ENTRIES(fgn::detail::graph::NodeEdgesOp)
FGN_DECLARE_CUDA_FILTER_ROWS(fgn::detail::graph::CarriedPairsOp)

namespace fgn {

namespace g = detail::graph;

namespace {
int bits_for(std::size_t bound) {
  int bits = 1;
  while (bits < 32 && (std::size_t{1} << bits) < bound) ++bits;
  return bits;
}
void copy_device(Context& ctx, std::uint32_t* dst, const std::uint32_t* src, std::size_t n) {
  if (n > 0) detail::copy_bytes(dst, ctx.space(), src, ctx.space(), n * sizeof(std::uint32_t), ctx.stream());
}
}  // namespace

NodeGraph::NodeGraph(MemorySpace s)
    : offsets(s), src(s), dst(s), t_offsets(s), t_edges(s), weight(s), distance(s), node_particle(s) {}

nn::GraphView NodeGraph::view() const {
  return {num_nodes,  num_nodes,  num_edges,  offsets.data(), src.data(), dst.data(),
          with_transpose ? t_offsets.data() : nullptr, with_transpose ? t_edges.data() : nullptr};
}

GraphBuilder::GraphBuilder(Context& ctx, const GridSpec& grid)
    : spec_(grid),
      boundary_grid_(ctx.space(), grid),
      fluid_grid_(ctx.space(), grid),
      node_grid_(ctx.space(), grid),
      list_(ctx.space()),
      used_(ctx.space()),
      slot_(ctx.space()),
      keys_(ctx.space()),
      keys_sorted_(ctx.space()),
      ids_(ctx.space()),
      counts_(ctx.space()),
      node_x_(ctx.space()) {}

void GraphBuilder::set_boundary(Context& ctx, Span<const Vec3> boundary) {
  nb_ = static_cast<std::uint32_t>(boundary.size());
  boundary_grid_.bin_async(ctx, boundary, 0);
}

void GraphBuilder::finish_transpose(Context& ctx, NodeGraph& out) {
  if (!out.with_transpose) return;
  const std::uint32_t E = out.num_edges;
  out.t_offsets.resize(std::size_t{out.num_nodes} + 1);
  out.t_edges.resize(E);
  if (!ctx.is_cuda()) {
    // The counting sort by source gives the stable sort's permutation and the offsets in one go.
    nn::build_transpose(out.num_nodes, E, out.src.data(), out.t_offsets.data(), out.t_edges.data());
    return;
  }
  keys_sorted_.resize(E);
  ids_.resize(E);
  detail::parallel_for(ctx, E, g::IotaOp{ids_.data()});
  // Stable sort by source: the edges of each source in increasing edge order.
  detail::sort_pairs(ctx, out.src.data(), keys_sorted_.data(), ids_.data(), out.t_edges.data(), E,
                     bits_for(std::size_t{out.num_nodes} + 1));
  detail::bin_starts(ctx, keys_sorted_.data(), E, out.num_nodes, out.t_offsets.data());
}

void GraphBuilder::build_advection(Context& ctx, Span<const Vec3> x, std::uint32_t nb, float cutoff,
                                   NodeGraph& out) {
  FGN_EXPECTS(nb == nb_ && boundary_grid_.is_binned(), "GraphBuilder: the boundary (", nb,
              " particles) was not set with set_boundary");
  FGN_EXPECTS(x.size() >= nb, "GraphBuilder: fewer positions than boundary particles");
  const auto nf = static_cast<std::uint32_t>(x.size() - nb);
  const Span<const Vec3> fluid(x.data() + nb, nf);
  fluid_grid_.bin_async(ctx, fluid, nb);
  find_neighbors(ctx, {fluid, nb}, cutoff, {&boundary_grid_, &fluid_grid_}, list_);
  used_.resize(std::max<std::uint32_t>(nb, 1));
  slot_.resize(std::max<std::uint32_t>(nb, 1));
  used_.fill_zero(ctx.stream());
  detail::parallel_for_entries(ctx, nf, list_.offsets().data(), g::MarkUsedOp{list_.indices().data(), nb, used_.data()});
  const std::uint32_t used = detail::exclusive_scan(ctx, used_.data(), slot_.data(), nb);
  out.num_centres = nf;
  out.num_nodes = nf + used;
  out.num_edges = static_cast<std::uint32_t>(list_.num_entries());
  out.node_particle.resize(out.num_nodes);
  detail::parallel_for(ctx, std::size_t{nf} + nb,
                       g::AdvectionNodesOp{used_.data(), slot_.data(), nb, nf, out.node_particle.data()});
  out.offsets.resize(std::size_t{out.num_nodes} + 1);
  copy_device(ctx, out.offsets.data(), list_.offsets().data(), std::size_t{nf} + 1);
  detail::parallel_for(ctx, used, g::FillOp{out.num_edges, out.offsets.data() + nf + 1});
  out.src.resize(out.num_edges);
  out.dst.resize(out.num_edges);
  out.weight.resize(out.num_edges);
  out.distance.resize(out.num_edges);
  detail::parallel_for_entries(ctx, nf, list_.offsets().data(),
                               g::AdvectionEdgesOp{list_.indices().data(), slot_.data(), x.data(), nb, nf, cutoff,
                                                   out.src.data(), out.dst.data(), out.weight.data(),
                                                   out.distance.data()});
  finish_transpose(ctx, out);
}

void GraphBuilder::build_collision(Context& ctx, const NodeGraph& g1, Span<const Vec3> x,
                                   Span<const ParticleKind> kind, float cutoff, NodeGraph& out) {
  const std::uint32_t rows = g1.num_centres;
  counts_.resize(std::size_t{rows} + 1);
  g::ClosePairsOp op{g1.src.data(), g1.node_particle.data(), x.data(), kind.data(), cutoff * cutoff,
                     nullptr,        nullptr,                nullptr};
  detail::count_kept(ctx, rows, g1.offsets.data(), op, counts_.data());
  out.num_nodes = g1.num_nodes;
  out.num_centres = g1.num_centres;
  out.offsets.resize(std::size_t{out.num_nodes} + 1);
  const std::uint32_t total = detail::exclusive_scan(ctx, counts_.data(), out.offsets.data(), rows);
  detail::parallel_for(ctx, std::size_t{out.num_nodes} + 1 - rows, g::FillOp{total, out.offsets.data() + rows});
  out.num_edges = total;
  out.src.resize(total);
  out.dst.resize(total);
  out.distance.resize(total);
  out.weight.resize(total);
  out.weight.fill_zero(ctx.stream());  // the edge network does not weigh its edges
  op.src_out = out.src.data();
  op.dst_out = out.dst.data();
  op.distance_out = out.distance.data();
  detail::compact_kept(ctx, rows, g1.offsets.data(), op, out.offsets.data());
  out.node_particle.resize(out.num_nodes);
  copy_device(ctx, out.node_particle.data(), g1.node_particle.data(), out.num_nodes);
  finish_transpose(ctx, out);
}

void GraphBuilder::carried_nodes(Context& ctx, Span<const Vec3> x, Span<const std::uint8_t> carry, NodeGraph& out) {
  FGN_EXPECTS(carry.size() == x.size(), "GraphBuilder: ", carry.size(), " flags for ", x.size(), " particles");
  const auto n = static_cast<std::uint32_t>(x.size());
  used_.resize(std::max<std::uint32_t>(n, 1));
  slot_.resize(std::max<std::uint32_t>(n, 1));
  detail::parallel_for(ctx, n, g::FlagToCountOp{carry.data(), used_.data()});
  const std::uint32_t m = detail::exclusive_scan(ctx, used_.data(), slot_.data(), n);
  out.num_nodes = out.num_centres = m;
  out.node_particle.resize(m);
  node_x_.resize(m);
  detail::parallel_for(ctx, n, g::CarriedNodesOp{carry.data(), slot_.data(), x.data(), out.node_particle.data(),
                                                 node_x_.data()});
}

void GraphBuilder::build_pressure(Context& ctx, Span<const Vec3> x, Span<const std::uint8_t> carry, float cutoff,
                                  NodeGraph& out) {
  carried_nodes(ctx, x, carry, out);
  const std::uint32_t m = out.num_nodes;
  const Span<const Vec3> nodes(node_x_.data(), m);
  node_grid_.bin_async(ctx, nodes, 0);
  find_neighbors(ctx, {nodes, 0}, cutoff, {&node_grid_}, list_);
  out.num_edges = static_cast<std::uint32_t>(list_.num_entries());
  out.offsets.resize(std::size_t{m} + 1);
  copy_device(ctx, out.offsets.data(), list_.offsets().data(), std::size_t{m} + 1);
  out.src.resize(out.num_edges);
  out.dst.resize(out.num_edges);
  out.weight.resize(out.num_edges);
  out.distance.resize(out.num_edges);
  detail::parallel_for_entries(ctx, m, list_.offsets().data(),
                               g::NodeEdgesOp{list_.indices().data(), node_x_.data(), cutoff, out.src.data(),
                                              out.dst.data(), out.weight.data(), out.distance.data()});
  finish_transpose(ctx, out);
}

void GraphBuilder::build_pressure(Context& ctx, Span<const Vec3> x, Span<const std::uint8_t> carry, float cutoff,
                                  const NeighborList& list, std::uint32_t first, NodeGraph& out) {
  FGN_EXPECTS(list.num_rows() == x.size(), "GraphBuilder: a neighbour list of ", list.num_rows(), " rows for ",
              x.size(), " particles");
  FGN_EXPECTS(list.radius() >= cutoff, "GraphBuilder: a neighbour list at ", list.radius(),
              " m cannot give the pairs within ", cutoff, " m");
  carried_nodes(ctx, x, carry, out);
  const std::uint32_t m = out.num_nodes;
  const auto n = static_cast<std::uint32_t>(x.size());
  counts_.resize(std::size_t{m} + 1);
  g::CarriedPairsOp op{list.indices().data(), carry.data(), slot_.data(), x.data(), first, cutoff,
                       nullptr,               nullptr,      nullptr,      nullptr};
  detail::count_kept(ctx, n, list.offsets().data(), op, counts_.data());
  out.offsets.resize(std::size_t{m} + 1);
  out.num_edges = detail::exclusive_scan(ctx, counts_.data(), out.offsets.data(), m);
  detail::parallel_for(ctx, 1, g::FillOp{out.num_edges, out.offsets.data() + m});
  out.src.resize(out.num_edges);
  out.dst.resize(out.num_edges);
  out.weight.resize(out.num_edges);
  out.distance.resize(out.num_edges);
  op.src = out.src.data();
  op.dst = out.dst.data();
  op.weight = out.weight.data();
  op.distance = out.distance.data();
  detail::compact_kept(ctx, n, list.offsets().data(), op, out.offsets.data());
  finish_transpose(ctx, out);
}

}  // namespace fgn
