// The two graph networks of the paper (DESIGN.md §4), composed of the operations of nn/ops.hpp, with
// forward and backward passes on either backend:
//
//  NodeNetwork (advection and pressure nets, paper §3.3):
//    h⁰ = ε(f)                                   encoder MLP           eq. (5)
//    M_i = Σ_j h_j W(r_ij) / Σ_j W(r_ij)           kernel-weighted mean  eqs. (6), (7)
//          or another message function (paper Table 3; NetworkConfig::Message):
//            mean: W ≡ 1 (GraphSAGE's mean aggregator);
//            gcn:  M_i = Σ_j h_j / sqrt(d̂_i d̂_j), d̂ = degree + 1 (GCN's symmetric normalisation; the
//                  self-loop's own term is h_i in Φ's input);
//            gn:   M_i = Σ_j Θ([h_i, h_j]) W(r_ij) / Σ_j W(r_ij), an edge MLP per pair (a graph network's
//                  edge update), averaged with the kernel, the edges' only geometric attribute here;
//          layers = 0: an MLP per particle
//    h_i ← Φ([h_i, M_i]) (+ h_i)                  update MLP            eq. (8)   × layers
//    o_i = γ(h_i)                                 decoder MLP           eq. (9)
//  EdgeNetwork (collision net, paper §3.4):
//    e⁰_ij = ε(q_ij);  h⁰_i = Σ_j e⁰_ij                                 eqs. (10), (11)
//    m_ij = Θ([e_ij, h_j]);  e_ij ← m_ij (+ e_ij)                       eqs. (12), (14)
//    M_i = Σ_j m_ij;  h_i ← Φ([h_i, M_i]) (+ h_i)                        eqs. (13), (15)   × layers
//    u_ij = γ(e_ij);  U_i = Σ_j u_ij                                     eqs. (16), (17)
//  (the node update of the last edge layer feeds nothing and is not computed).
//
// Every MLP applies ReLU after each layer but the last. Widths, depths, residual connections and the
// kernel radius are data (NetworkConfig), stored in the model file: ablations are configurations.
#pragma once

#include <cstdint>
#include <deque>
#include <string>
#include <vector>

#include "fgn/buffer.hpp"
#include "fgn/context.hpp"
#include "fgn/nn/tensor.hpp"

namespace fgn::nn {

struct NetworkConfig {
  enum class Kind { node, edge } kind = Kind::node;
  int inputs = 0;                  // node features (node network) or edge features (edge network)
  int outputs = 0;
  int latent = 64;
  std::vector<int> encoder_hidden{32};  // encoder [inputs, 32, latent]
  std::vector<int> update_hidden{32};   // Φ [2 latent, 32, latent]
  std::vector<int> message_hidden{32};  // Θ [2 latent, 32, latent] (edge network; node network: message gn)
  std::vector<int> decoder_hidden{32};  // decoder [latent, 32, outputs]
  int layers = 2;                  // rounds of message passing
  bool residual = true;            // h ← h + Φ(...) (and e ← e + Θ(...))
  // Node network: the message function (paper Table 3, the header above): neighbours averaged by
  // the MPS kernel W(r_ij) (FGN's, eq. 7), with equal weights (GraphSAGE's mean), summed with GCN's
  // degree normalisation, or passed through an edge MLP and averaged by the kernel (GN). mean and
  // gcn ignore the edges' kernel weights.
  enum class Message { kernel, mean, gcn, gn } message = Message::kernel;
};
const char* to_string(NetworkConfig::Message m);
// The message function named `name` ("kernel", "mean", "gcn", "gn"); false for any other name.
bool message_from_string(const std::string& name, NetworkConfig::Message& m);
// Whether the network's forward pass reads the graph's transpose (GraphView t_offsets, t_edges):
// only GCN's degree normalisation does. Every backward pass reads it.
bool forward_needs_transpose(const NetworkConfig& config);

// Layer sizes of one MLP and where its parameters sit in the network's flat parameter array.
struct MlpLayout {
  std::vector<int> sizes;     // sizes[0] = input width (of both halves together for a split input)
  int split = 0;              // > 0: the input is the concatenation [a | b] with a of this width
  std::vector<std::size_t> weight_offset, bias_offset;  // per layer
};

// The parameter layout of a network: every MLP and the total count.
struct NetworkLayout {
  MlpLayout encoder, decoder;
  std::vector<MlpLayout> update;   // per layer (node network: all layers; edge network: layers − 1)
  std::vector<MlpLayout> message;  // per layer (edge network; node network with message gn)
  std::size_t parameter_count = 0;
  // Named slices ("encoder.0.weight", "update.1.bias", …) in file order.
  struct Slice {
    std::string name;
    std::size_t offset;
    int rows, cols;  // cols = 0 for biases
  };
  std::vector<Slice> slices;
};

NetworkLayout make_layout(const NetworkConfig& config);
// Validates a configuration (positive widths, at least one layer for edge networks, …).
void check_config(const NetworkConfig& config, const std::string& where);

// PyTorch-style initialisation (uniform in ±1/sqrt(fan_in) for weights and biases), from a seed.
std::vector<float> initial_parameters(const NetworkConfig& config, std::uint64_t seed);

// A graph sample as the networks see it (all in one memory space):
//  nodes: num_nodes rows; the graph's edges go into destination nodes (num_dst == num_nodes, nodes
//  without in-edges simply receive nothing); kernel weights per edge for the node network; edge
//  features per edge for the edge network.
template <class T>
struct GraphBatch {
  GraphView graph;
  const T* edge_weight = nullptr;   // node network: W(r_ij, r0) per edge
  MatrixView<const T> features;     // node network: num_nodes × inputs; edge network: num_edges × inputs
  std::uint32_t output_rows = 0;    // the first output_rows nodes are decoded (the others feed messages only)
};

// Activations kept from a forward pass for the backward pass.
template <class T>
struct NetworkCache {
  explicit NetworkCache(MemorySpace space);
  std::deque<Matrix<T>> mats;  // the networks hand out slots in a fixed order; a deque keeps references stable
  Buffer<T> wsum;
  Buffer<T> ones;  // the edges' weights of message `mean`
  Buffer<T> coef;  // the edges' coefficients of messages `gcn` and `gn` (nn::gcn_edge_weights, normalise_edge_weights)
};

template <class T>
class Network {
 public:
  Network(const NetworkConfig& config, MemorySpace space);

  const NetworkConfig& config() const { return config_; }
  const NetworkLayout& layout() const { return layout_; }
  std::size_t parameter_count() const { return layout_.parameter_count; }

  // Runs the network; `out` gets output_rows × outputs (node network) or num_nodes × outputs (edge
  // network: U_i summed over in-edges; only rows with in-edges are non-zero). `params` holds
  // parameter_count values in the context's memory space. With a cache, keeps what backward needs.
  void forward(Context& ctx, const T* params, const GraphBatch<T>& batch, Matrix<T>& out,
               NetworkCache<T>* cache) const;
  // The same output as forward, bit for bit, for inference only: `cache` serves as scratch and holds
  // nothing backward could use. On the CPU, each MLP of the node network runs block of rows by block
  // of rows with its activations kept in cache (ReLU, residual add and the kernel-weighted mean that
  // feeds it done in the same pass); otherwise this is forward.
  void infer(Context& ctx, const T* params, const GraphBatch<T>& batch, Matrix<T>& out, NetworkCache<T>& cache) const;
  // Accumulates (+=) the gradient of the loss with respect to the parameters into `grad`, given the
  // gradient `dout` of the loss with respect to forward's output.
  // (The cache also serves as the backward's scratch space.)
  void backward(Context& ctx, const T* params, const GraphBatch<T>& batch, NetworkCache<T>& cache,
                MatrixView<const T> dout, T* grad) const;

 private:
  NetworkConfig config_;
  NetworkLayout layout_;
  MemorySpace space_;
};

}  // namespace fgn::nn
