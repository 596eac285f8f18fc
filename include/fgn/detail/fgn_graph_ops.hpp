// Operations that build the FGN graphs (fgn_graphs.hpp) on either backend.
#pragma once

#include <cmath>
#include <cstdint>

#include "fgn/config.hpp"
#include "fgn/detail/mps_kernels.hpp"
#include "fgn/particles.hpp"
#include "fgn/vec3.hpp"

namespace fgn::detail::graph {

// used[j] = 1 for every boundary particle j < nb that a row of the list reaches (parallel_for_entries
// over the list). Several entries may write the same 1: a benign race, the result does not depend
// on the order.
struct MarkUsedOp {
  const std::uint32_t* indices;
  std::uint32_t nb;
  std::uint32_t* used;
  FGN_HD void operator()(std::uint32_t, std::uint32_t e) const {
    const std::uint32_t j = indices[e];
    if (j < nb) used[j] = 1u;
  }
};

// Nodes of graph 1: fluid particle k is node k; used boundary particle j is node nf + slot[j].
struct AdvectionNodesOp {
  const std::uint32_t* used;
  const std::uint32_t* slot;
  std::uint32_t nb, nf;
  std::uint32_t* node_particle;
  FGN_HD void operator()(std::uint32_t i) const {  // over nf + nb
    if (i < nf) {
      node_particle[i] = nb + i;
    } else {
      const std::uint32_t j = i - nf;
      if (used[j]) node_particle[nf + slot[j]] = j;
    }
  }
};

// Edge e of row r (centre node r, particle nb + r) from a list of global particle indices
// (parallel_for_entries over the list).
struct AdvectionEdgesOp {
  const std::uint32_t* indices;
  const std::uint32_t* slot;
  const Vec3* x;
  std::uint32_t nb, nf;
  float cutoff;
  std::uint32_t* src;
  std::uint32_t* dst;
  float* weight;
  float* distance;
  FGN_HD void operator()(std::uint32_t r, std::uint32_t e) const {
    const std::uint32_t j = indices[e];
    src[e] = j >= nb ? j - nb : nf + slot[j];
    dst[e] = r;
    const float d = std::sqrt(distance2(x[j], x[nb + r]));
    distance[e] = d;
    weight[e] = mps_weight(d, cutoff);
  }
};

// offsets[r] for rows without edges (sources only): all equal to the edge count.
struct FillOp {
  std::uint32_t value;
  std::uint32_t* out;
  FGN_HD void operator()(std::uint32_t i) const { out[i] = value; }
};

struct IotaOp {
  std::uint32_t* out;
  FGN_HD void operator()(std::uint32_t i) const { out[i] = i; }
};

// Close pairs, a filter over graph 1's rows (count_kept / compact_kept): keep an edge when its ends
// are closer than the cutoff at x and the source is no dummy; kept edges are written in order.
struct ClosePairsOp {
  const std::uint32_t* src;
  const std::uint32_t* node_particle;
  const Vec3* x;
  const ParticleKind* kind;
  float cutoff2;
  std::uint32_t* src_out;  // compact pass
  std::uint32_t* dst_out;
  float* distance_out;
  FGN_HD std::uint32_t out_row(std::uint32_t r) const { return r; }
  FGN_HD bool keep(std::uint32_t r, std::uint32_t e, float& d2) const {
    const std::uint32_t j = node_particle[src[e]];
    if (kind[j] == ParticleKind::dummy) return false;
    d2 = distance2(x[j], x[node_particle[r]]);
    return d2 < cutoff2;
  }
  FGN_HD void emit(std::uint32_t r, std::uint32_t e, std::uint32_t w, float d2) const {
    src_out[w] = src[e];
    dst_out[w] = r;
    distance_out[w] = std::sqrt(d2);
  }
};

// Graph 2 nodes: node_particle[slot[i]] = i for carried particles; their positions.
struct CarriedNodesOp {
  const std::uint8_t* carry;
  const std::uint32_t* slot;
  const Vec3* x;
  std::uint32_t* node_particle;
  Vec3* node_x;
  FGN_HD void operator()(std::uint32_t i) const {
    if (carry[i]) {
      node_particle[slot[i]] = i;
      node_x[slot[i]] = x[i];
    }
  }
};

struct FlagToCountOp {
  const std::uint8_t* flags;
  std::uint32_t* out;
  FGN_HD void operator()(std::uint32_t i) const { out[i] = flags[i] ? 1u : 0u; }
};

// Edge e of graph 2's row r (node indices in the list already; parallel_for_entries over the list).
struct NodeEdgesOp {
  const std::uint32_t* indices;
  const Vec3* node_x;
  float cutoff;
  std::uint32_t* src;
  std::uint32_t* dst;
  float* weight;
  float* distance;
  FGN_HD void operator()(std::uint32_t r, std::uint32_t e) const {
    const std::uint32_t j = indices[e];
    src[e] = j;
    dst[e] = r;
    const float d = std::sqrt(distance2(node_x[j], node_x[r]));
    distance[e] = d;
    weight[e] = mps_weight(d, cutoff);
  }
};

// Graph 2 from a neighbour list of the same positions at a radius of at least the cutoff, a filter
// over the list's rows (count_kept / compact_kept): row i of the list holds the neighbours of x[i]
// as global indices, x[0] being global index `first` (lower indices, the dummies, carry no
// pressure). Keeps the pairs of carried particles closer than the cutoff, in the list's order, as
// the edges into node slot[i].
struct CarriedPairsOp {
  const std::uint32_t* indices;
  const std::uint8_t* carry;
  const std::uint32_t* slot;
  const Vec3* x;
  std::uint32_t first;
  float cutoff;
  std::uint32_t* src;  // compact pass
  std::uint32_t* dst;
  float* weight;
  float* distance;
  FGN_HD std::uint32_t out_row(std::uint32_t i) const { return carry[i] ? slot[i] : 0xFFFFFFFFu; }
  FGN_HD bool keep(std::uint32_t i, std::uint32_t e, float& d2) const {
    const std::uint32_t j = indices[e];
    if (j < first || !carry[j - first]) return false;
    d2 = distance2(x[j - first], x[i]);
    return d2 < cutoff * cutoff;
  }
  FGN_HD void emit(std::uint32_t i, std::uint32_t e, std::uint32_t w, float d2) const {
    const float d = std::sqrt(d2);
    src[w] = slot[indices[e] - first];
    dst[w] = slot[i];
    distance[w] = d;
    weight[w] = mps_weight(d, cutoff);
  }
};

}  // namespace fgn::detail::graph
