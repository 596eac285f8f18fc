// Supervised training of the three networks on MPS labels (paper §4.1, DESIGN.md §4): each net on its
// own, MSE on standardised targets (eq. 27; the pressure net optionally adds its residual in the MPS
// pressure equation, eq. 32), Adam with a step learning-rate schedule, a held-out split evaluated
// every epoch, checkpoints a killed run resumes from, seeded shuffling.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "fgn/backend.hpp"
#include "fgn/dataset.hpp"
#include "fgn/evaluation.hpp"
#include "fgn/nn/model.hpp"
#include "fgn/span.hpp"

namespace fgn {

struct TrainSettings {
  nn::NetRole role = nn::NetRole::advection;
  nn::NetworkConfig config;       // default: nn::default_config(role)
  float cutoff_l0 = 0.f;          // default: nn::default_cutoff(role)
  int epochs = 10;
  double learning_rate = 1e-3;
  int lr_step_epochs = 3;         // the rate is multiplied by lr_gamma every this many epochs
  double lr_gamma = 1.0 / 3.0;
  double holdout = 0.1;           // the last fraction of every scene's frames is held out
  std::size_t max_frames = 0;     // training frames per epoch (0: all), a seeded random subset
  std::size_t stats_frames = 400; // frames the standardisation statistics are taken from
  std::uint64_t seed = 0;
  // Pressure net only: weight α of the physics term of the loss, L = MSE + α ‖A p̂ − b‖²/‖b‖², with
  // A p = b the frame's MPS pressure equation (eq. 32) at its state (x**, u**) over the pressure
  // unknowns and p̂ the de-standardised prediction (unclamped; 0 on unknowns that are not nodes).
  // The equation is assembled every step in the training context's memory (PressureEquationBuffers,
  // evaluation.hpp): on the GPU the outputs and their gradient stay on the device. 0: the
  // standardised MSE alone.
  double residual_weight = 0.0;
  // Fine-tuning: training starts from this network (its role's) instead of a fresh one, keeping its
  // architecture, cutoff and standardisation, with a fresh optimiser state; `config` and
  // `cutoff_l0` are then ignored. Null: a new network, standardised on the data.
  const nn::NetModel* init = nullptr;
  // With `init` (a six-feature pressure net): widen it to read w_sum too (nn::with_weight_sum), the
  // new feature standardised on the data.
  bool add_weight_sum = false;
  std::string checkpoint;         // written after every epoch (empty: none)
  bool resume = false;            // continue from `checkpoint`
  bool quiet = false;
  // Called after every training step with the steps done and the steps of the whole run (progress).
  std::function<void(std::size_t done, std::size_t total)> on_step;
};

struct EpochReport {
  int epoch = 0;                  // 1-based
  double train_loss = 0.0;        // mean of the per-frame losses (standardised units)
  double holdout_loss = 0.0;
  // With a residual weight: the mean of ‖A p̂ − b‖²/‖b‖² over the training and held-out frames
  // (0 without one). The losses above stay the standardised MSE.
  double train_residual = 0.0, holdout_residual = 0.0;
  double learning_rate = 0.0;
  double seconds = 0.0;
  double ms_per_step = 0.0;       // training step: sample build, forward, backward, Adam
  std::size_t steps = 0;
};

// All frames of some datasets, in host memory.
struct TrainingData {
  struct Scene {
    DatasetSceneInfo info;
    HostParticles boundary;
    std::vector<LabelFrame> frames;
  };
  std::vector<Scene> scenes;
  float l0 = 0.f, dt = 0.f;
  std::size_t frames() const;
};
// Reads every scene of the files (all must share l0 and dt).
TrainingData load_training_data(const std::vector<std::string>& paths);

// Trains one network; returns it with its standardisation, parameters and a training record.
// `on_epoch` is called after every epoch (progress, logs).
nn::NetModel train_network(Context& ctx, const TrainingData& data, const TrainSettings& settings,
                           const std::function<void(const EpochReport&)>& on_epoch);

// The loss of a network on frames of a dataset (standardised MSE, as in training), frames
// [first, last) of every scene given as fractions of its frame count.
double evaluate_loss(Context& ctx, const TrainingData& data, const nn::NetModel& net, float l0, double first,
                     double last);

// The errors of a network on one frame, in physical units (paper Table 2, DESIGN.md §6).
struct NetFrameError {
  std::size_t scene = 0, frame = 0;
  double loss = 0;         // standardised MSE, as in training
  // Normalised MAE (eq. 31), mean over the output rows of |ŷ_i − y_i| / |y_i| (vector norms; rows with
  // y_i = 0 are skipped): advection of u̇ = g + ν∇²u, collision of Δv over particles with close pairs,
  // pressure of p over the particles carrying pressure.
  double nmae = 0;
  // Σ_i |ŷ_i − y_i| / Σ_i |y_i|: the advection net's viscous part ν∇²u alone (the part it learns), Δv, p;
  // with its two sums, to pool frames (a frame at rest has Σ_i |y_i| ≈ 0).
  double relative_l1 = 0, abs_error_sum = 0, abs_label_sum = 0;
  double rmse = 0;         // root mean square of |ŷ_i − y_i| (m/s², m/s or Pa)
  std::size_t rows = 0;
  // Pressure net: ‖A p̂ − b‖/‖b‖ of the prediction in the frame's MPS pressure equation (eq. 32), and
  // the same of the MPS label itself (its CG tolerance plus the clamping of negative pressures).
  double tolerance = 0, label_tolerance = 0;
};

// Per-frame errors on frames [first, last) of every scene (fractions of its frame count), at most
// `max_per_scene` frames per scene (evenly spaced; 0: all).
std::vector<NetFrameError> evaluate_network(Context& ctx, const TrainingData& data, const nn::NetModel& net, float l0,
                                            double first, double last, std::size_t max_per_scene = 0);

}  // namespace fgn
