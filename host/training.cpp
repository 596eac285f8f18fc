// Training of the graph networks on MPS labels (include/fgn/training.hpp).
#include "fgn/training.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <map>
#include <memory>
#include <numeric>
#include <random>
#include <sstream>

#include "fgn/build_info.hpp"
#include "fgn/detail/fgn_feature_ops.hpp"
#include "fgn/detail/parallel.hpp"
#include "fgn/error.hpp"
#include "fgn/evaluation.hpp"
#include "fgn/fgn_graphs.hpp"
#include "fgn/nn/ops.hpp"
#include "hdf5_util.hpp"

FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::features::AdvectionFeaturesOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::features::CollisionFeaturesOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::features::PressureFeaturesOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::features::WeightSumOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::features::Vec3TargetOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::features::ScalarTargetOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::features::HasEdgesOp)

namespace fgn {

namespace ft = detail::features;
using nn::NetRole;

std::size_t TrainingData::frames() const {
  std::size_t n = 0;
  for (const auto& s : scenes) n += s.frames.size();
  return n;
}

TrainingData load_training_data(const std::vector<std::string>& paths) {
  FGN_EXPECTS(!paths.empty(), "no training data given");
  TrainingData d;
  for (const std::string& path : paths) {
    DatasetReader r(path);
    for (std::size_t k = 0; k < r.num_scenes(); ++k) {
      TrainingData::Scene s;
      s.info = r.scene(k);
      s.boundary = r.boundary(k);
      for (std::size_t f = 0; f < r.num_frames(k); ++f) s.frames.push_back(r.read_frame(k, f));
      if (d.scenes.empty()) {
        d.l0 = s.info.physics.l0;
        d.dt = s.info.physics.dt;
      }
      FGN_EXPECTS(std::abs(s.info.physics.l0 - d.l0) <= 1e-6f * d.l0 && std::abs(s.info.physics.dt - d.dt) <= 1e-6f * d.dt,
                  path, ": scene '", s.info.name, "' has l0 = ", s.info.physics.l0, ", dt = ", s.info.physics.dt,
                  "; the first scene has l0 = ", d.l0, ", dt = ", d.dt, " (one model is trained at one resolution)");
      d.scenes.push_back(std::move(s));
    }
  }
  FGN_EXPECTS(d.frames() > 0, "the training data holds no frames");
  return d;
}

namespace {

// The advection net learns ∇²u = (a_adv − g)/ν (a_adv = g + ν∇²u, eq. 19): the same function for
// every viscosity. Inviscid scenes have no viscous label (scale 0).
float inverse_viscosity(const TrainingData::Scene& scene) {
  const float nu = scene.info.physics.viscosity;
  return nu > 0.f ? 1.f / nu : 0.f;
}

// One training sample on the context's backend: the graph, the network inputs and the targets.
struct Sample {
  explicit Sample(MemorySpace s) : graph(s), features(s), target(s), mask(s) {}
  NodeGraph graph;
  nn::Matrix<float> features, target;
  Buffer<std::uint8_t> mask;  // per output row (collision only)
  bool masked = false;
  std::uint32_t output_rows = 0;
  nn::GraphBatch<float> batch() const {
    nn::GraphBatch<float> b;
    b.graph = graph.view();
    b.edge_weight = graph.weight.data();
    b.features = features.view();
    b.output_rows = output_rows;
    return b;
  }
};

// Builds samples of one role from host frames; keeps per-scene device state (boundary, grids).
class SampleBuilder {
 public:
  // `equation`: a pressure sample also assembles its frame's MPS pressure equation (equation()), for
  // the residual loss term; a net that reads the divergence takes it from that assembly either way.
  SampleBuilder(Context& ctx, const TrainingData& data, const nn::NetModel& net, bool equation = false)
      : ctx_(ctx), data_(data), role_(net.role), cutoff_(net.cutoff_l0 * data.l0),
        inputs_(net.inputs.size()), divergence_(nn::reads_divergence(net)), weight_sum_(nn::reads_weight_sum(net)),
        equation_needed_(divergence_ || equation), x_(ctx.space()), v_(ctx.space()), kind_(ctx.space()),
        nstar_(ctx.space()), carry_(ctx.space()), field_(ctx.space()), pressure_(ctx.space()),
        divergence_buf_(ctx.space()), weight_sum_buf_(ctx.space()), boundary_x_(ctx.space()), graph1_(ctx.space()),
        equation_(ctx) {}

  // The MPS pressure equation of the last pressure sample built (with `equation`, or a divergence net).
  PressureEquationBuffers& equation() { return equation_; }

  // Builds the sample of frame f of scene k with the given standardisation.
  void build(std::size_t k, std::size_t f, const ft::Standardizer& in, const ft::Standardizer& out, Sample& s) {
    const TrainingData::Scene& scene = data_.scenes[k];
    const LabelFrame& fr = scene.frames[f];
    GraphBuilder& gb = builder(k);
    const auto nb = static_cast<std::uint32_t>(scene.boundary.size());
    const auto nf = static_cast<std::uint32_t>(fr.fluid());
    const std::size_t n = std::size_t{nb} + nf;
    const float dt = scene.info.physics.dt;
    const IntermediateStates st = intermediate_states(fr, dt);
    // Particle-level arrays: boundary (static, zero velocity) then fluid.
    std::vector<Vec3> x(n), v(n, Vec3{});
    std::vector<ParticleKind> kind(n, ParticleKind::fluid);
    for (std::uint32_t i = 0; i < nb; ++i) {
      x[i] = scene.boundary.position[i];
      kind[i] = scene.boundary.kind[i];
    }
    const Vec3 g = scene.info.physics.gravity;
    s.masked = false;
    if (role_ == NetRole::advection || role_ == NetRole::collision) {
      for (std::uint32_t i = 0; i < nf; ++i) {
        x[nb + i] = fr.x[i];
        v[nb + i] = fr.v[i];
      }
      upload(x, v, kind);
      gb.build_advection(ctx_, x_.view(), nb, role_ == NetRole::advection ? cutoff_ : cutoff_advection(), graph1_);
    }
    if (role_ == NetRole::advection) {
      NodeGraph& gr = graph1_;
      s.features.resize(gr.num_nodes, 8);
      const float log_nu = std::log10(std::max(scene.info.physics.viscosity, 1e-12f));
      detail::parallel_for(ctx_, gr.num_nodes,
                           ft::AdvectionFeaturesOp{gr.node_particle.data(), v_.data(), kind_.data(), g, log_nu, in,
                                                   s.features.data()});
      field_.copy_from_host(fr.a_adv.data(), nf, ctx_.stream());
      s.output_rows = gr.num_centres;
      s.target.resize(gr.num_centres, 3);
      detail::parallel_for(ctx_, gr.num_centres,
                           ft::Vec3TargetOp{gr.node_particle.data(), field_.data(), g, inverse_viscosity(scene), nb, out,
                                            s.target.data()});
      std::swap(s.graph, graph1_);
    } else if (role_ == NetRole::collision) {
      // Close pairs at x*, velocities v*.
      for (std::uint32_t i = 0; i < nf; ++i) {
        x[nb + i] = st.x_star[i];
        v[nb + i] = st.v_star[i];
      }
      upload(x, v, kind);
      gb.build_collision(ctx_, graph1_, x_.view(), kind_.view(), cutoff_, s.graph);
      NodeGraph& gr = s.graph;
      s.features.resize(gr.num_edges, 6);
      detail::parallel_for(ctx_, gr.num_edges,
                           ft::CollisionFeaturesOp{gr.src.data(), gr.dst.data(), gr.node_particle.data(), x_.data(),
                                                   v_.data(), in, s.features.data()});
      field_.copy_from_host(fr.dv.data(), nf, ctx_.stream());
      s.output_rows = gr.num_nodes;
      s.target.resize(gr.num_nodes, 3);
      s.target.fill_zero(ctx_.stream());
      detail::parallel_for(ctx_, gr.num_centres,
                           ft::Vec3TargetOp{gr.node_particle.data(), field_.data(), Vec3{}, 1.f, nb, out, s.target.data()});
      s.mask.resize(gr.num_nodes);
      s.mask.fill_zero(ctx_.stream());
      detail::parallel_for(ctx_, gr.num_centres, ft::HasEdgesOp{gr.offsets.data(), s.mask.data()});
      s.masked = true;
    } else {
      // Pressure: the particles carrying pressure at x** (fluid with n* ≥ β n0, listed walls).
      const float threshold = static_cast<float>(scene.info.mps.surface_beta * scene.info.lattice.n0);
      std::vector<float> nstar(n, 0.f), p(n, 0.f);
      std::vector<std::uint8_t> carry(n, 0);
      for (std::size_t w = 0; w < fr.wall_index.size(); ++w) {
        const std::uint32_t i = fr.wall_index[w];
        nstar[i] = fr.wall_n_star[w];
        p[i] = fr.wall_p[w];
        carry[i] = 1;
      }
      for (std::uint32_t i = 0; i < nf; ++i) {
        x[nb + i] = st.x_2star[i];
        v[nb + i] = st.v_2star[i];
        nstar[nb + i] = fr.n_star[i];
        p[nb + i] = fr.p[i];
        carry[nb + i] = fr.n_star[i] >= threshold ? 1 : 0;
      }
      upload(x, v, kind);
      nstar_.copy_from_host(nstar.data(), n, ctx_.stream());
      carry_.copy_from_host(carry.data(), n, ctx_.stream());
      pressure_.resize(n);
      pressure_.copy_from_host(p.data(), n, ctx_.stream());
      if (equation_needed_) {
        // The frame's MPS pressure equation at x**, in the context's memory; its ⟨∇·u⟩ (the solver's
        // operator, as FgnSolver computes it before the pressure net) is the sixth feature.
        const HostParticles all = with_fluid(scene.boundary, Span<const Vec3>(st.x_2star.data(), nf),
                                             Span<const Vec3>(st.v_2star.data(), nf));
        equation_.assemble(scene_of(scene.info), scene.info.lattice, all);
      }
      if (divergence_) {  // per particle: 0 on the dummies, then the equation's rows
        const std::uint32_t nd = equation_.first();
        FGN_EXPECTS(nd + equation_.rows() == n, "pressure sample: ", nd + equation_.rows(), " equation particles for ",
                    n, " sample particles");
        divergence_buf_.resize(n);
        divergence_buf_.fill_zero(ctx_.stream());
        detail::copy_bytes(divergence_buf_.data() + nd, ctx_.space(), equation_.divergence(), ctx_.space(),
                           (n - nd) * sizeof(float), ctx_.stream());
      }
      gb.build_pressure(ctx_, x_.view(), carry_.view(), cutoff_, s.graph);
      NodeGraph& gr = s.graph;
      s.features.resize(gr.num_nodes, inputs_);
      if (weight_sum_) {
        weight_sum_buf_.resize(gr.num_nodes);
        detail::parallel_for(ctx_, gr.num_nodes,
                             ft::WeightSumOp{gr.offsets.data(), gr.weight.data(), weight_sum_buf_.data()});
      }
      detail::parallel_for(ctx_, gr.num_nodes,
                           ft::PressureFeaturesOp{gr.node_particle.data(), v_.data(), nstar_.data(), kind_.data(),
                                                  divergence_ ? divergence_buf_.data() : nullptr,
                                                  static_cast<float>(1.0 / scene.info.lattice.n0), dt, in,
                                                  s.features.data(), weight_sum_ ? weight_sum_buf_.data() : nullptr});
      s.output_rows = gr.num_nodes;
      s.target.resize(gr.num_nodes, 1);
      detail::parallel_for(ctx_, gr.num_nodes,
                           ft::ScalarTargetOp{gr.node_particle.data(), pressure_.data(), out, s.target.data()});
    }
  }

 private:
  float cutoff_advection() const { return nn::default_cutoff(NetRole::advection) * data_.l0; }

  GraphBuilder& builder(std::size_t k) {
    auto it = builders_.find(k);
    if (it != builders_.end()) return *it->second;
    const TrainingData::Scene& scene = data_.scenes[k];
    Vec3 lo, hi;
    scene.boundary.bounds(lo, hi);
    if (scene.boundary.size() == 0) {
      lo = {-1, -1, -1};
      hi = {1, 1, 1};
    }
    // Room above open tanks for splashes (points outside the grid are still found exactly).
    hi.z += hi.z - lo.z;
    const float radius = std::max(cutoff_, cutoff_advection());
    auto b = std::make_unique<GraphBuilder>(ctx_, make_grid(lo, hi, radius));
    boundary_x_.resize(scene.boundary.size());
    boundary_x_.copy_from_host(scene.boundary.position.data(), scene.boundary.size());
    b->set_boundary(ctx_, boundary_x_.view());
    ctx_.synchronize();  // boundary_x_ is reused by the next scene's builder
    return *builders_.emplace(k, std::move(b)).first->second;
  }

  void upload(const std::vector<Vec3>& x, const std::vector<Vec3>& v, const std::vector<ParticleKind>& kind) {
    x_.copy_from_host(x.data(), x.size(), ctx_.stream());
    v_.copy_from_host(v.data(), v.size(), ctx_.stream());
    kind_.copy_from_host(kind.data(), kind.size(), ctx_.stream());
  }

  Context& ctx_;
  const TrainingData& data_;
  NetRole role_;
  float cutoff_;
  std::size_t inputs_;    // the net's features
  bool divergence_;       // the pressure net reads dt ⟨∇·u⟩ (nn::reads_divergence)
  bool weight_sum_;       // and Σ_j W_ij over its graph-2 edges (nn::reads_weight_sum)
  bool equation_needed_;  // pressure samples assemble their equation
  Buffer<Vec3> x_, v_;
  Buffer<ParticleKind> kind_;
  Buffer<float> nstar_;
  Buffer<std::uint8_t> carry_;
  Buffer<Vec3> field_;
  Buffer<float> pressure_, divergence_buf_, weight_sum_buf_;
  Buffer<Vec3> boundary_x_;
  NodeGraph graph1_;
  std::map<std::size_t, std::unique_ptr<GraphBuilder>> builders_;
  PressureEquationBuffers equation_;
};

// The frames [first, last) (fractions) of every scene, as (scene, frame) pairs.
std::vector<std::pair<std::size_t, std::size_t>> frame_range(const TrainingData& d, double first, double last) {
  std::vector<std::pair<std::size_t, std::size_t>> out;
  for (std::size_t k = 0; k < d.scenes.size(); ++k) {
    const std::size_t n = d.scenes[k].frames.size();
    const auto a = static_cast<std::size_t>(std::floor(first * static_cast<double>(n)));
    const auto b = static_cast<std::size_t>(std::floor(last * static_cast<double>(n)));
    for (std::size_t f = a; f < b && f < n; ++f) out.emplace_back(k, f);
  }
  return out;
}

// Column means and standard deviations of the raw features and targets over some frames. Constant
// columns keep std 1 (they carry no information, and dividing by 0 would not do). The collision
// target keeps mean 0: its prediction is a sum over edges, and a node without edges must get 0.
void standardisation(Context& ctx, SampleBuilder& sb, const std::vector<std::pair<std::size_t, std::size_t>>& frames,
                     NetRole role, nn::NetModel& net) {
  const ft::Standardizer identity;
  Sample s(ctx.space());
  const std::size_t ni = net.inputs.size(), no = net.outputs.size();
  std::vector<double> si(ni, 0), qi(ni, 0), so(no, 0), qo(no, 0);
  double ci = 0, co = 0;
  for (const auto& [k, f] : frames) {
    sb.build(k, f, identity, identity, s);
    const auto feat = s.features.buffer().to_host();
    const auto targ = s.target.buffer().to_host();
    const auto mask = s.masked ? s.mask.to_host() : std::vector<std::uint8_t>{};
    for (std::size_t r = 0; r < s.features.rows(); ++r) {
      for (std::size_t c = 0; c < ni; ++c) {
        const double x = feat[r * ni + c];
        si[c] += x;
        qi[c] += x * x;
      }
      ci += 1;
    }
    for (std::size_t r = 0; r < s.target.rows(); ++r) {
      if (s.masked && !mask[r]) continue;
      for (std::size_t c = 0; c < no; ++c) {
        const double x = targ[r * no + c];
        so[c] += x;
        qo[c] += x * x;
      }
      co += 1;
    }
  }
  auto finish = [](const std::vector<double>& s1, const std::vector<double>& s2, double n, bool zero_mean,
                   std::vector<float>& mean, std::vector<float>& stdv) {
    for (std::size_t c = 0; c < s1.size(); ++c) {
      const double m = n > 0 ? s1[c] / n : 0.0;
      const double var = n > 0 ? (zero_mean ? s2[c] / n : std::max(0.0, s2[c] / n - m * m)) : 0.0;
      double sd = std::sqrt(var);
      if (!(sd > 1e-12 * (std::abs(m) + 1e-30)) || !std::isfinite(sd) || sd < 1e-30) sd = 1.0;
      mean[c] = zero_mean ? 0.f : static_cast<float>(m);
      stdv[c] = static_cast<float>(sd);
    }
  };
  finish(si, qi, ci, false, net.input_mean, net.input_std);
  finish(so, qo, co, role == NetRole::collision, net.output_mean, net.output_std);
}

struct Trainer {
  Context& ctx;
  const TrainingData& data;
  nn::NetModel& net;
  nn::Network<float> network;
  SampleBuilder builder;
  Sample sample;
  nn::NetworkCache<float> cache;
  nn::Matrix<float> out, dout;
  Buffer<float> params, grad, m, v;
  Buffer<double> loss;
  ft::Standardizer in, outs;
  double residual_weight;  // TrainSettings::residual_weight (pressure net)
  double residual = 0.0;   // ‖A p̂ − b‖²/‖b‖² of the last step (with a residual weight)

  Trainer(Context& c, const TrainingData& d, nn::NetModel& n, double residual_weight_ = 0.0)
      : ctx(c), data(d), net(n), network(n.config, c.space()), builder(c, d, n, residual_weight_ > 0),
        sample(c.space()), cache(c.space()), out(c.space()), dout(c.space()), params(c.space()), grad(c.space()),
        m(c.space()), v(c.space()), loss(1, c.space()), residual_weight(residual_weight_) {
    params.copy_from_host(net.parameters.data(), net.parameters.size());
    grad.resize(params.size());
    m.resize(params.size());
    v.resize(params.size());
    m.fill_zero();
    v.fill_zero();
    in = ft::make_standardizer(net.input_mean, net.input_std);
    outs = ft::make_standardizer(net.output_mean, net.output_std);
  }

  // Forward (and with `learn`, backward and one Adam step) on one frame; returns the loss.
  double step(std::size_t k, std::size_t f, bool learn, float lr, int t) {
    builder.build(k, f, in, outs, sample);
    const nn::GraphBatch<float> b = sample.batch();
    network.forward(ctx, params.data(), b, out, &cache);
    dout.resize(out.rows(), out.cols());
    nn::mse_loss<float>(ctx, out.view(), sample.target.view(), sample.masked ? sample.mask.data() : nullptr,
                        dout.view(), loss.data());
    if (residual_weight > 0) residual = residual_term(learn);
    if (learn) {
      grad.fill_zero(ctx.stream());
      network.backward(ctx, params.data(), b, cache, dout.view(), grad.data());
      nn::adam_step(ctx, params.data(), grad.data(), m.data(), v.data(), params.size(), lr, 0.9f, 0.999f, 1e-8f, t);
    }
    double l = 0;
    detail::copy_bytes(&l, MemorySpace::host, loss.data(), ctx.space(), sizeof(double), ctx.stream());
    ctx.synchronize();
    return l;
  }

  // The physics term of the pressure net's loss on the sample just built, in the frame's pressure
  // equation at (x**, u**) that the builder assembled, for the outputs of the forward pass just run;
  // with `learn` its gradient is added to dout.
  double residual_term(bool learn) {
    const std::size_t rows = sample.output_rows;
    FGN_EXPECTS(out.rows() >= rows && sample.graph.node_particle.size() >= rows, "pressure residual term: ", rows,
                " output rows, ", out.rows(), " outputs, ", sample.graph.node_particle.size(), " nodes");
    return builder.equation().residual_term(Span<const std::uint32_t>(sample.graph.node_particle.data(), rows),
                                            out.data(), net.output_mean[0], net.output_std[0], residual_weight,
                                            learn ? dout.data() : nullptr);
  }
};

void write_checkpoint(const std::string& path, const nn::NetModel& net, const Trainer& tr, float l0, float dt,
                      int epoch, int t) {
  nn::FgnModel model;
  model.l0 = l0;
  model.dt = dt;
  model.description = "training checkpoint";
  nn::NetModel snapshot = net;
  snapshot.parameters = tr.params.to_host();
  model.slot(net.role) = snapshot;
  const std::string tmp = path + ".tmp";
  nn::save_model(tmp, model, true);
  {
    h5::File f = h5::open_file(tmp, H5F_ACC_RDWR);
    h5::Group g = h5::create_group(f, "training_state");
    h5::write_attribute_int64(g, "epoch", epoch);
    h5::write_attribute_int64(g, "adam_step", t);
    const auto mv = tr.m.to_host(), vv = tr.v.to_host();
    h5::write_dataset(g, "adam_m", mv.data(), mv.size(), 0);
    h5::write_dataset(g, "adam_v", vv.data(), vv.size(), 0);
    h5::check(f.close(), tmp, "close");
  }
  FGN_EXPECTS(std::rename(tmp.c_str(), path.c_str()) == 0, "cannot move the checkpoint into place: ", path);
}

}  // namespace

nn::NetModel train_network(Context& ctx, const TrainingData& data, const TrainSettings& st,
                           const std::function<void(const EpochReport&)>& on_epoch) {
  FGN_EXPECTS(st.epochs >= 1, "training needs at least one epoch");
  FGN_EXPECTS(st.holdout >= 0 && st.holdout < 1, "the held-out fraction must be in [0, 1), got ", st.holdout);
  FGN_EXPECTS(std::isfinite(st.residual_weight) && st.residual_weight >= 0,
              "the residual weight must be a finite number ≥ 0, got ", st.residual_weight);
  FGN_EXPECTS(st.residual_weight == 0 || st.role == NetRole::pressure,
              "the residual weight (the pressure-equation term of the loss) applies to the pressure net only, not the ",
              nn::to_string(st.role), " net");
  nn::NetModel net;
  if (st.init) {
    FGN_EXPECTS(st.init->role == st.role, "cannot fine-tune the ", nn::to_string(st.role), " net from a ",
                nn::to_string(st.init->role), " net");
    net = st.add_weight_sum ? nn::with_weight_sum(*st.init) : *st.init;
  } else {
    nn::NetworkConfig config = st.config;
    if (config.inputs == 0) config = nn::default_config(st.role);
    net = nn::new_net(st.role, config, st.cutoff_l0 > 0 ? st.cutoff_l0 : nn::default_cutoff(st.role), st.seed);
  }
  const float cutoff = net.cutoff_l0;

  const auto train_frames = frame_range(data, 0.0, 1.0 - st.holdout);
  const auto held_frames = frame_range(data, 1.0 - st.holdout, 1.0);
  FGN_EXPECTS(!train_frames.empty(), "no training frames (holdout ", st.holdout, ")");

  int start_epoch = 1, t = 0;
  std::vector<float> resume_m, resume_v;
  if (st.resume) {
    FGN_EXPECTS(!st.checkpoint.empty(), "--resume needs a checkpoint path");
    const nn::FgnModel ck = nn::load_model(st.checkpoint);
    net = ck.net(st.role);
    h5::File f = h5::open_file(st.checkpoint, H5F_ACC_RDONLY);
    h5::Group g = h5::open_group(f, "training_state");
    start_epoch = static_cast<int>(h5::read_attribute_int64(g, "epoch")) + 1;
    t = static_cast<int>(h5::read_attribute_int64(g, "adam_step"));
    h5::Dataset dm = h5::open_dataset(g, "adam_m"), dv = h5::open_dataset(g, "adam_v");
    FGN_EXPECTS(h5::require<float>(dm, 0) == net.parameters.size() && h5::require<float>(dv, 0) == net.parameters.size(),
                st.checkpoint, ": optimiser state does not match the network");
    resume_m = h5::read_all<float>(dm, 0);
    resume_v = h5::read_all<float>(dv, 0);
  } else if (!st.init || st.add_weight_sum) {
    // Standardisation from up to stats_frames training frames, evenly spaced; of a widened net only
    // the new feature's.
    nn::NetModel standardised = net;
    SampleBuilder sb(ctx, data, standardised);
    std::vector<std::pair<std::size_t, std::size_t>> stats;
    const std::size_t every = std::max<std::size_t>(1, train_frames.size() / std::max<std::size_t>(1, st.stats_frames));
    for (std::size_t i = 0; i < train_frames.size(); i += every) stats.push_back(train_frames[i]);
    standardisation(ctx, sb, stats, st.role, standardised);
    if (st.init) {
      net.input_mean.back() = standardised.input_mean.back();
      net.input_std.back() = standardised.input_std.back();
    } else {
      net = std::move(standardised);
    }
  }

  Trainer tr(ctx, data, net, st.residual_weight);
  if (!resume_m.empty()) {
    tr.m.copy_from_host(resume_m.data(), resume_m.size());
    tr.v.copy_from_host(resume_v.data(), resume_v.size());
  }
  std::ostringstream record;
  record << "fgn train --net " << nn::to_string(st.role) << " (commit " << git_commit() << "): " << data.scenes.size()
         << " scenes, " << train_frames.size() << " training and " << held_frames.size() << " held-out frames, "
         << st.epochs << " epochs, Adam lr " << st.learning_rate << " x" << st.lr_gamma << " every "
         << st.lr_step_epochs << " epochs, seed " << st.seed << ", cutoff " << cutoff << " l0";
  if (st.residual_weight > 0)
    record << ", loss MSE + " << st.residual_weight << " |A p - b|^2/|b|^2 (pressure equation)";
  if (st.init)
    record << ", fine-tuned from the net of [" << st.init->training << "]"
           << (st.add_weight_sum ? " widened to read w_sum" : "");
  record << ";";
  for (int epoch = start_epoch; epoch <= st.epochs; ++epoch) {
    const auto t0 = std::chrono::steady_clock::now();
    const double lr = st.learning_rate * std::pow(st.lr_gamma, (epoch - 1) / std::max(1, st.lr_step_epochs));
    std::vector<std::size_t> order(train_frames.size());
    std::iota(order.begin(), order.end(), std::size_t{0});
    std::mt19937_64 rng(st.seed * 1000003ull + static_cast<std::uint64_t>(epoch));
    std::shuffle(order.begin(), order.end(), rng);
    if (st.max_frames > 0 && order.size() > st.max_frames) order.resize(st.max_frames);
    double sum = 0, residual_sum = 0;
    const std::size_t per_epoch = order.size();
    const std::size_t total = per_epoch * static_cast<std::size_t>(st.epochs - start_epoch + 1);
    std::size_t done = per_epoch * static_cast<std::size_t>(epoch - start_epoch);
    for (std::size_t i : order) {
      sum += tr.step(train_frames[i].first, train_frames[i].second, true, static_cast<float>(lr), ++t);
      residual_sum += tr.residual;
      if (st.on_step) st.on_step(++done, total);
    }
    const auto t1 = std::chrono::steady_clock::now();
    double held = 0, held_residual = 0;
    for (const auto& [k, f] : held_frames) {
      held += tr.step(k, f, false, 0.f, t);
      held_residual += tr.residual;
    }
    EpochReport rep;
    rep.epoch = epoch;
    rep.train_loss = sum / static_cast<double>(order.size());
    rep.holdout_loss = held_frames.empty() ? 0.0 : held / static_cast<double>(held_frames.size());
    rep.train_residual = residual_sum / static_cast<double>(order.size());
    rep.holdout_residual = held_frames.empty() ? 0.0 : held_residual / static_cast<double>(held_frames.size());
    rep.learning_rate = lr;
    rep.steps = order.size();
    rep.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    rep.ms_per_step = 1e3 * std::chrono::duration<double>(t1 - t0).count() / static_cast<double>(order.size());
    record << " epoch " << epoch << ": train " << rep.train_loss << ", held out " << rep.holdout_loss;
    if (st.residual_weight > 0)
      record << " (residual train " << rep.train_residual << ", held out " << rep.holdout_residual << ")";
    record << ";";
    if (!st.checkpoint.empty()) write_checkpoint(st.checkpoint, net, tr, data.l0, data.dt, epoch, t);
    if (on_epoch) on_epoch(rep);
  }
  net.parameters = tr.params.to_host();
  net.training = record.str();
  return net;
}

double evaluate_loss(Context& ctx, const TrainingData& data, const nn::NetModel& net, float l0, double first,
                     double last) {
  FGN_EXPECTS(std::abs(l0 - data.l0) <= 1e-6f * l0, "the model was trained at l0 = ", l0, ", the data has ", data.l0);
  nn::NetModel copy = net;
  Trainer tr(ctx, data, copy);
  const auto frames = frame_range(data, first, last);
  double sum = 0;
  for (const auto& [k, f] : frames) sum += tr.step(k, f, false, 0.f, 1);
  return frames.empty() ? 0.0 : sum / static_cast<double>(frames.size());
}

}  // namespace fgn

namespace fgn {

std::vector<NetFrameError> evaluate_network(Context& ctx, const TrainingData& data, const nn::NetModel& net, float l0,
                                            double first, double last, std::size_t max_per_scene) {
  FGN_EXPECTS(std::abs(l0 - data.l0) <= 1e-6f * l0, "the model was trained at l0 = ", l0, ", the data has ", data.l0);
  nn::NetModel copy = net;
  Trainer tr(ctx, data, copy);
  auto frames = frame_range(data, first, last);
  if (max_per_scene > 0) {
    std::vector<std::pair<std::size_t, std::size_t>> kept;
    for (std::size_t k = 0; k < data.scenes.size(); ++k) {
      std::vector<std::pair<std::size_t, std::size_t>> mine;
      for (const auto& kf : frames)
        if (kf.first == k) mine.push_back(kf);
      const std::size_t every = std::max<std::size_t>(1, (mine.size() + max_per_scene - 1) / max_per_scene);
      for (std::size_t i = 0; i < mine.size(); i += every) kept.push_back(mine[i]);
    }
    frames = std::move(kept);
  }
  const ft::Standardizer& outs = tr.outs;
  const std::size_t cols = net.outputs.size();
  std::vector<NetFrameError> result;
  for (const auto& [k, f] : frames) {
    NetFrameError e;
    e.scene = k;
    e.frame = f;
    e.loss = tr.step(k, f, false, 0.f, 1);
    const auto pred = tr.out.buffer().to_host(), targ = tr.sample.target.buffer().to_host();
    const auto mask = tr.sample.masked ? tr.sample.mask.to_host() : std::vector<std::uint8_t>{};
    const auto node_particle = tr.sample.graph.node_particle.to_host();
    const TrainingData::Scene& scene = data.scenes[k];
    const Vec3 g = scene.info.physics.gravity;
    const bool adv = net.role == NetRole::advection;
    const bool prs = net.role == NetRole::pressure;
    std::vector<float> p_hat;  // pressure: per particle (the solution; the simulator clamps it at 0)
    if (prs) p_hat.assign(scene.boundary.size() + scene.frames[f].fluid(), 0.f);
    double nmae = 0, l1 = 0, l1_ref = 0, sq = 0;
    std::size_t n_nmae = 0;
    for (std::size_t r = 0; r < tr.sample.output_rows; ++r) {
      if (tr.sample.masked && !mask[r]) continue;
      Vec3 yh{}, y{};
      float* ph = &yh.x;
      float* pt = &y.x;
      for (std::size_t c = 0; c < cols; ++c) {
        ph[c] = outs.inverse(static_cast<int>(c), pred[r * cols + c]);
        pt[c] = outs.inverse(static_cast<int>(c), targ[r * cols + c]);
      }
      if (prs) p_hat[node_particle[r]] = yh.x;
      // The advection net predicts ∇²u: its acceleration is u̇ = g + ν∇²u.
      const double nu = adv ? static_cast<double>(scene.info.physics.viscosity) : 1.0;
      const double err = nu * norm(yh - y);
      l1 += err;
      l1_ref += nu * norm(y);
      sq += err * err;
      const double ref = adv ? norm(g + static_cast<float>(nu) * y) : norm(y);
      if (ref > 0) {
        nmae += err / ref;
        ++n_nmae;
      }
      ++e.rows;
    }
    e.nmae = n_nmae ? nmae / static_cast<double>(n_nmae) : 0.0;
    e.relative_l1 = l1_ref > 0 ? l1 / l1_ref : 0.0;
    e.abs_error_sum = l1;
    e.abs_label_sum = l1_ref;
    e.rmse = e.rows ? std::sqrt(sq / static_cast<double>(e.rows)) : 0.0;
    if (prs) {
      // The frame's state after the collision (x**, u**), boundary first, and the MPS labels.
      const LabelFrame& fr = scene.frames[f];
      const IntermediateStates st = intermediate_states(fr, scene.info.physics.dt);
      const HostParticles all = with_fluid(scene.boundary, Span<const Vec3>(st.x_2star.data(), fr.fluid()),
                                           Span<const Vec3>(st.v_2star.data(), fr.fluid()));
      std::vector<float> p_label(all.size(), 0.f);
      for (std::size_t w = 0; w < fr.wall_index.size(); ++w) p_label[fr.wall_index[w]] = fr.wall_p[w];
      for (std::size_t i = 0; i < fr.fluid(); ++i) p_label[scene.boundary.size() + i] = fr.p[i];
      const Scene sc = scene_of(scene.info);
      const auto residual = [&](const std::vector<float>& p) {
        return pressure_equation_residual(sc, scene.info.lattice, all, Span<const float>(p.data(), p.size())).relative();
      };
      e.tolerance = residual(p_hat);
      e.label_tolerance = residual(p_label);
    }
    result.push_back(e);
  }
  return result;
}

}  // namespace fgn
