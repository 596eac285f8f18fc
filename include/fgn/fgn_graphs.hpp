// The graphs FGN runs its networks on (DESIGN.md §4), built the same way for training and inference:
//
//  graph 1 (advection net, and the collision net's close pairs): centres are the fluid particles,
//    sources every particle within the advection cutoff of a centre at xⁿ (boundary particles
//    included). Nodes are the fluid particles, then the boundary particles some centre reaches.
//  collision pairs: the edges of graph 1 whose ends are closer than the collision cutoff at x*
//    (distances recomputed), dummy partners left out; same nodes.
//  graph 2 (pressure net): nodes are the pressure-carrying particles (fluid and wall with
//    n* ≥ β n0) at x**, edges every pair within the pressure cutoff.
//
// Edges go from a source node to a centre node (rows of destinations, nn::GraphView), with the
// MPS kernel weight W(r, r0) = r0/r − 1 (paper eq. 6) and, where asked for, the transpose (the
// lists by source) that the backward pass and GCN's message function need.
#pragma once

#include <cstdint>

#include "fgn/buffer.hpp"
#include "fgn/context.hpp"
#include "fgn/neighbor_search.hpp"
#include "fgn/nn/tensor.hpp"
#include "fgn/particles.hpp"

namespace fgn {

struct NodeGraph {
  explicit NodeGraph(MemorySpace space);
  std::uint32_t num_nodes = 0;
  std::uint32_t num_centres = 0;  // nodes [0, num_centres) have in-edges; the others only send
  std::uint32_t num_edges = 0;
  Buffer<std::uint32_t> offsets, src, dst, t_offsets, t_edges;  // see nn::GraphView
  Buffer<float> weight;                                         // W(r_ij, r0) per edge
  Buffer<float> distance;                                       // |x_i − x_j| per edge, m
  Buffer<std::uint32_t> node_particle;                          // particle index of each node
  // Whether the builder makes t_offsets and t_edges. Inference of the kernel, mean and GN message
  // functions reads only the lists by destination (nn::forward_needs_transpose); without the
  // transpose, view() leaves those two null.
  bool with_transpose = true;
  nn::GraphView view() const;
};

// Builds the graphs of one particle configuration. Holds the grids and scratch between calls.
class GraphBuilder {
 public:
  // `grid` must cover the domain at the largest cutoff used (make_grid(domain, radius)).
  GraphBuilder(Context& ctx, const GridSpec& grid);

  // Bins the boundary particles (positions [0, nb) of the array passed later); call again when they move.
  void set_boundary(Context& ctx, Span<const Vec3> boundary);

  // Graph 1 at `cutoff` (m) from positions x (all particles: boundary [0, nb) then fluid [nb, n)).
  void build_advection(Context& ctx, Span<const Vec3> x, std::uint32_t nb, float cutoff, NodeGraph& out);
  // Close pairs: the edges of `graph1` shorter than `cutoff` at positions x (same particle indexing),
  // without dummy partners; out has graph1's nodes.
  void build_collision(Context& ctx, const NodeGraph& graph1, Span<const Vec3> x, Span<const ParticleKind> kind,
                       float cutoff, NodeGraph& out);
  // Graph 2 over the particles with carry[i] != 0 (indices into x) at `cutoff`.
  void build_pressure(Context& ctx, Span<const Vec3> x, Span<const std::uint8_t> carry, float cutoff, NodeGraph& out);
  // The same graph from `list`, a neighbour list of the positions x at a radius of at least
  // `cutoff` (row i: the neighbours of x[i]; entries are global indices, x[0] being `first`), by
  // keeping its carried pairs within the cutoff instead of searching again. Within a row the edges
  // follow the list's order, not the search's.
  void build_pressure(Context& ctx, Span<const Vec3> x, Span<const std::uint8_t> carry, float cutoff,
                      const NeighborList& list, std::uint32_t first, NodeGraph& out);

 private:
  // Graph 2's nodes: the carried particles in index order (node_particle, and their positions in node_x_).
  void carried_nodes(Context& ctx, Span<const Vec3> x, Span<const std::uint8_t> carry, NodeGraph& out);
  void finish_transpose(Context& ctx, NodeGraph& g);
  GridSpec spec_;
  CellGrid boundary_grid_, fluid_grid_, node_grid_;
  NeighborList list_;
  Buffer<std::uint32_t> used_, slot_, keys_, keys_sorted_, ids_, counts_;
  Buffer<Vec3> node_x_;
  std::uint32_t nb_ = 0;
};

}  // namespace fgn
