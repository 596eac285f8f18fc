// `fgn train --net NET --data DATA.h5 --out MODEL.h5`: trains networks on MPS labels.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <memory>
#include <string>
#include <vector>

#include "cli/commands.hpp"
#include "cli/output_file.hpp"
#include "cli/progress.hpp"
#include "fgn/backend.hpp"
#include "fgn/build_info.hpp"
#include "fgn/context.hpp"
#include "fgn/error.hpp"
#include "fgn/nn/model.hpp"
#include "fgn/training.hpp"

namespace fgn::cli {
namespace {

struct TrainCommand {
  std::string net = "all";
  std::vector<std::string> data;
  std::string out, base, init, checkpoint, log, backend = "auto";
  int epochs = 10, lr_step = 3, layers = -1, latent = -1;
  std::string message = "kernel";
  double lr = 1e-3, lr_gamma = 1.0 / 3.0, holdout = 0.1, cutoff = -1, residual_weight = 0;
  std::size_t max_frames = 0;
  std::uint64_t seed = 0;
  bool resume = false, overwrite = false, quiet = false, no_divergence = false, weight_sum = false,
       message_given = false;
};

// A model read with --base or --init must have been trained at the data's l0 (and, to start from,
// at its dt too).
void expect_trained_like(const std::string& path, const nn::FgnModel& m, const TrainingData& data, bool same_dt) {
  FGN_EXPECTS(std::abs(m.l0 - data.l0) <= 1e-6f * data.l0 && (!same_dt || std::abs(m.dt - data.dt) <= 1e-6f * data.dt),
              path, ": trained at l0 = ", m.l0, " m and dt = ", m.dt, " s, the data has l0 = ", data.l0,
              " m and dt = ", data.dt, " s");
}

int run_train(const TrainCommand& c) {
  const Backend backend = resolve_backend(c.backend);
  const std::vector<nn::NetRole> roles = nn::parse_net_roles(c.net);
  FGN_EXPECTS(!c.resume || roles.size() == 1, "--resume continues one network: give --net");
  FGN_EXPECTS(std::isfinite(c.residual_weight) && c.residual_weight >= 0, "--residual-weight must be ≥ 0, got ",
              c.residual_weight);
  FGN_EXPECTS(c.residual_weight == 0 || (roles.size() == 1 && roles[0] == nn::NetRole::pressure),
              "--residual-weight (the pressure-equation term of the loss) applies to the pressure net only: give --net "
              "pressure (got --net ", c.net, ")");
  const bool trains_pressure = std::find(roles.begin(), roles.end(), nn::NetRole::pressure) != roles.end();
  FGN_EXPECTS(!c.no_divergence || trains_pressure, "--no-divergence applies to the pressure net only (got --net ",
              c.net, ")");
  FGN_EXPECTS(!c.weight_sum || trains_pressure, "--weight-sum applies to the pressure net only (got --net ", c.net,
              ")");
  FGN_EXPECTS(!(c.weight_sum && c.no_divergence),
              "--weight-sum adds a seventh feature after div_dt: it cannot go with --no-divergence");
  if (!c.overwrite) {
    std::ifstream exists(c.out);
    FGN_EXPECTS(!exists.good(), c.out, " exists (use --overwrite to replace it)");
  }
  const TrainingData data = load_training_data(c.data);
  nn::FgnModel model;
  if (!c.base.empty()) {
    model = nn::load_model(c.base);
    expect_trained_like(c.base, model, data, false);
  }
  nn::FgnModel init;
  if (!c.init.empty()) {
    FGN_EXPECTS(c.layers < 0 && c.latent < 0 && c.cutoff < 0 && !c.no_divergence && !c.message_given,
                "--init keeps the architecture and cutoff of the nets it starts from: drop --layers, --latent, "
                "--cutoff, --message and --no-divergence");
    init = nn::load_model(c.init);
    expect_trained_like(c.init, init, data, true);
    for (nn::NetRole role : roles)
      FGN_EXPECTS(init.has(role), c.init, ": the model has no ", nn::to_string(role), " network to start from");
  }
  model.l0 = data.l0;
  model.dt = data.dt;
  model.description = "FGN model trained by fgn train on " + std::to_string(data.scenes.size()) + " scenes";
  OutputFile log;
  if (!c.log.empty()) {
    log = open_output(c.log, "the training log");
    std::fprintf(log.get(), "net,epoch,train_loss,holdout_loss,learning_rate,seconds,ms_per_step,steps,train_residual,"
                           "holdout_residual\n");
  }
  Context ctx(backend);
  if (!c.quiet)
    std::fprintf(stderr, "fgn train: %zu scenes, %zu frames, l0 %g m, dt %g s, on %s\n", data.scenes.size(),
                 data.frames(), data.l0, data.dt, device_description(backend).c_str());
  for (nn::NetRole role : roles) {
    TrainSettings st;
    st.role = role;
    st.config = nn::default_config(role);
    if (c.layers >= 0) st.config.layers = c.layers;
    if (c.latent > 0) st.config.latent = c.latent;
    if (st.config.kind == nn::NetworkConfig::Kind::node) nn::message_from_string(c.message, st.config.message);
    if (role == nn::NetRole::pressure && (c.no_divergence || c.weight_sum))  // nn::pressure_input_names
      st.config.inputs = c.no_divergence ? 5 : 7;
    st.cutoff_l0 = c.cutoff > 0 ? static_cast<float>(c.cutoff) : nn::default_cutoff(role);
    st.epochs = c.epochs;
    st.learning_rate = c.lr;
    st.lr_step_epochs = c.lr_step;
    st.lr_gamma = c.lr_gamma;
    st.holdout = c.holdout;
    st.max_frames = c.max_frames;
    st.seed = c.seed;
    st.residual_weight = c.residual_weight;
    if (!c.init.empty()) st.init = &init.net(role);
    // --weight-sum with --init: a six-feature pressure net is widened; one that reads w_sum already stays.
    st.add_weight_sum = st.init && c.weight_sum && role == nn::NetRole::pressure && !nn::reads_weight_sum(*st.init);
    st.checkpoint = c.checkpoint.empty() ? c.out + "." + nn::to_string(role) + ".ckpt" : c.checkpoint;
    st.resume = c.resume;
    const char* name = nn::to_string(role);
    std::unique_ptr<Progress> progress;
    st.on_step = [&](std::size_t done, std::size_t total) {
      if (!progress) progress = std::make_unique<Progress>(std::string(name) + " step", static_cast<std::int64_t>(total), c.quiet);
      progress->update(static_cast<std::int64_t>(done), "");
    };
    nn::NetModel net = train_network(ctx, data, st, [&](const EpochReport& r) {
      if (progress) progress->finish();
      if (!c.quiet) {
        std::fprintf(stderr, "%-9s epoch %2d/%d  train %.4e  held out %.4e  lr %.2e  %.1f s (%.2f ms/step)\n", name,
                     r.epoch, st.epochs, r.train_loss, r.holdout_loss, r.learning_rate, r.seconds, r.ms_per_step);
        if (st.residual_weight > 0)
          std::fprintf(stderr, "%-9s   |Ap-b|^2/|b|^2: train %.4e  held out %.4e (rms tolerance %.2f %%)\n", "",
                       r.train_residual, r.holdout_residual, 100.0 * std::sqrt(r.holdout_residual));
      }
      if (log) {
        std::fprintf(log.get(), "%s,%d,%.6e,%.6e,%.3e,%.3f,%.4f,%zu,%.6e,%.6e\n", name, r.epoch, r.train_loss,
                     r.holdout_loss, r.learning_rate, r.seconds, r.ms_per_step, r.steps, r.train_residual,
                     r.holdout_residual);
        std::fflush(log.get());
      }
    });
    model.slot(role) = std::move(net);
    // The model file holds every network finished so far: a run stopped later loses nothing done.
    nn::save_model(c.out, model, true);
    std::remove(st.checkpoint.c_str());
  }
  if (!c.quiet) std::fprintf(stderr, "wrote %s\n", c.out.c_str());
  return 0;
}

}  // namespace

void add_train_command(CLI::App& app) {
  auto c = std::make_shared<TrainCommand>();
  auto* cmd = app.add_subcommand("train", "Train the networks on MPS labels (datasets of fgn generate)");
  cmd->add_option("--net", c->net, "advection, collision, pressure or all")
      ->check(CLI::IsMember({"advection", "collision", "pressure", "all"}))
      ->capture_default_str();
  cmd->add_option("--data", c->data, "Dataset files (fgn generate)")->required()->check(CLI::ExistingFile);
  cmd->add_option("-o,--out", c->out, "Model file to write")->required();
  cmd->add_option("--base", c->base, "Model whose other networks the output keeps")->check(CLI::ExistingFile);
  cmd->add_option("--init", c->init,
                  "Model whose networks training starts from (fine-tuning: their architecture, cutoff and "
                  "standardisation are kept, the optimiser starts afresh)")
      ->check(CLI::ExistingFile);
  cmd->add_option("--epochs", c->epochs, "Epochs")->check(CLI::PositiveNumber)->capture_default_str();
  cmd->add_option("--lr", c->lr, "Adam learning rate")->check(CLI::PositiveNumber)->capture_default_str();
  cmd->add_option("--lr-step", c->lr_step, "Epochs between learning-rate decays")->check(CLI::PositiveNumber)->capture_default_str();
  cmd->add_option("--lr-gamma", c->lr_gamma, "Learning-rate decay factor")->check(CLI::PositiveNumber)->capture_default_str();
  cmd->add_option("--holdout", c->holdout, "Fraction of every scene's last frames held out")->capture_default_str();
  cmd->add_option("--max-frames", c->max_frames, "Training frames per epoch (0: all)")->capture_default_str();
  cmd->add_option("--seed", c->seed, "Seed (initialisation, shuffling)")->capture_default_str();
  cmd->add_option("--layers", c->layers, "Message-passing layers (default: the paper's)");
  cmd->add_option("--latent", c->latent, "Embedding width (default 64)");
  cmd->add_option("--message", c->message,
                  "Advection and pressure nets' message function (paper Table 3): neighbours averaged by the MPS "
                  "kernel (kernel: FGN, eq. 7), with equal weights (mean: GraphSAGE), summed with GCN's degree "
                  "normalisation (gcn), or through an edge MLP averaged by the kernel (gn: a graph network); "
                  "--layers 0 gives an MLP per particle")
      ->check(CLI::IsMember({"kernel", "mean", "gcn", "gn"}))
      ->capture_default_str();
  cmd->add_option("--cutoff", c->cutoff, "Graph radius in units of l0 (default: the net's)");
  cmd->add_option("--residual-weight", c->residual_weight,
                  "Pressure net: weight of ‖A p̂ − b‖²/‖b‖² (the MPS pressure equation) added to the MSE loss "
                  "(0: MSE only)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_flag("--no-divergence", c->no_divergence,
                "Pressure net: the paper's five features (velocity, number density, fluid flag) without dt·div u");
  cmd->add_flag("--weight-sum", c->weight_sum,
                "Pressure net: a seventh feature, the node's kernel-weight sum over its graph edges (small next to the "
                "free surface and the dummy layers); with --init, a six-feature net is widened to read it, starting "
                "from what it predicts");
  cmd->add_option("--backend", c->backend, "auto, cpu or cuda")->check(CLI::IsMember({"auto", "cpu", "cuda"}))->capture_default_str();
  cmd->add_option("--checkpoint", c->checkpoint, "Checkpoint file (default: <out>.<net>.ckpt)");
  cmd->add_flag("--resume", c->resume, "Continue from the checkpoint");
  cmd->add_option("--log", c->log, "CSV log of the epochs");
  cmd->add_flag("--overwrite", c->overwrite, "Replace an existing model file");
  cmd->add_flag("-q,--quiet", c->quiet, "No progress output");
  cmd->callback([c, cmd] {
    c->message_given = cmd->get_option("--message")->count() > 0;
    const int rc = run_train(*c);
    if (rc != 0) throw CLI::RuntimeError(rc);
  });
}

}  // namespace fgn::cli
