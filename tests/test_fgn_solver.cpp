// Model files, training on MPS labels and the FGN simulator: model round trips and refusals,
// training that lowers its loss and resumes from a checkpoint, per-network evaluation, and FGN
// rollouts on both backends (CPU and CUDA steps agree, with and without the fused inference).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <fstream>

#include "fgn/dataset.hpp"
#include "fgn/detail/fgn_feature_ops.hpp"
#include "fgn/detail/fgn_step_ops.hpp"
#include "fgn/error.hpp"
#include "fgn/fgn_solver.hpp"
#include "fgn/label_recorder.hpp"
#include "fgn/mps.hpp"
#include "fgn/nn/model.hpp"
#include "fgn/scene.hpp"
#include "fgn/training.hpp"
#include "test_fgn_util.hpp"
#include "test_util.hpp"

namespace fgn {
namespace {

using test::temp_path;

TEST(FgnModel, RoundTripsAndRefusesBadFiles) {
  const nn::FgnModel m = test::untrained_model(0.05f, 3);
  const std::string path = temp_path("fgn_model_roundtrip.h5");
  nn::save_model(path, m, true);
  EXPECT_THROW(nn::save_model(path, m, false), Error);  // exists
  const nn::FgnModel r = nn::load_model(path);
  EXPECT_FLOAT_EQ(r.l0, 0.05f);
  for (nn::NetRole role : {nn::NetRole::advection, nn::NetRole::collision, nn::NetRole::pressure}) {
    ASSERT_TRUE(r.has(role));
    EXPECT_EQ(r.net(role).parameters, m.net(role).parameters);
    EXPECT_EQ(r.net(role).output_std, m.net(role).output_std);
    EXPECT_EQ(r.net(role).config.layers, m.net(role).config.layers);
    EXPECT_EQ(r.net(role).config.message, nn::NetworkConfig::Message::kernel);
    EXPECT_FLOAT_EQ(r.net(role).cutoff_l0, m.net(role).cutoff_l0);
  }
  {  // GraphSAGE's mean aggregator (paper Table 3) is kept by the file.
    nn::FgnModel mean = m;
    mean.slot(nn::NetRole::pressure)->config.message = nn::NetworkConfig::Message::mean;
    const std::string mean_path = temp_path("fgn_model_mean.h5");
    nn::save_model(mean_path, mean, true);
    EXPECT_EQ(nn::load_model(mean_path).net(nn::NetRole::pressure).config.message, nn::NetworkConfig::Message::mean);
    EXPECT_EQ(nn::load_model(mean_path).net(nn::NetRole::advection).config.message, nn::NetworkConfig::Message::kernel);
    // A graph network's message function brings its edge MLPs' parameters along.
    nn::FgnModel gn = m;
    nn::NetworkConfig& gc = gn.slot(nn::NetRole::advection)->config;
    gc.message = nn::NetworkConfig::Message::gn;
    gn.slot(nn::NetRole::advection)->parameters = nn::initial_parameters(gc, 5);
    ASSERT_GT(gn.net(nn::NetRole::advection).parameters.size(), m.net(nn::NetRole::advection).parameters.size());
    const std::string gn_path = temp_path("fgn_model_gn.h5");
    nn::save_model(gn_path, gn, true);
    const nn::FgnModel back = nn::load_model(gn_path);
    EXPECT_EQ(back.net(nn::NetRole::advection).config.message, nn::NetworkConfig::Message::gn);
    EXPECT_EQ(back.net(nn::NetRole::advection).parameters, gn.net(nn::NetRole::advection).parameters);
  }
  EXPECT_THROW(nn::load_model(temp_path("no_such_model.h5")), Error);
  // A truncated copy and a file that is not HDF5.
  {
    std::ifstream in(path, std::ios::binary);
    std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    std::ofstream(temp_path("fgn_model_truncated.h5"), std::ios::binary) << bytes.substr(0, bytes.size() / 2);
    std::ofstream(temp_path("fgn_model_text.h5")) << "not a model";
  }
  EXPECT_THROW(nn::load_model(temp_path("fgn_model_truncated.h5")), Error);
  EXPECT_THROW(nn::load_model(temp_path("fgn_model_text.h5")), Error);
  // A model for another resolution, or one that lacks a network, does not run a scene.
  const Scene scene = test::small_tank();
  EXPECT_NO_THROW(nn::check_model_for_scene(r, path, scene));
  nn::FgnModel coarse = r;
  coarse.l0 = 0.1f;
  EXPECT_THROW(nn::check_model_for_scene(coarse, path, scene), Error);
  nn::FgnModel partial = r;
  partial.pressure.reset();
  EXPECT_THROW(nn::check_model_for_scene(partial, path, scene), Error);
}

// Pressure nets read dt·⟨∇·u⟩ as a sixth feature by default; nets of the five features without it
// (the paper's, and models made before it) still round-trip and load; other feature lists are refused.
TEST(FgnModel, PressureNetsWithAndWithoutTheDivergenceFeature) {
  const nn::NetModel full = nn::new_net(nn::NetRole::pressure, nn::default_config(nn::NetRole::pressure),
                                        nn::default_cutoff(nn::NetRole::pressure), 1);
  ASSERT_EQ(full.inputs.size(), 6u);
  EXPECT_EQ(full.inputs.back(), "div_dt");
  EXPECT_TRUE(nn::reads_divergence(full));
  nn::NetworkConfig five = nn::default_config(nn::NetRole::pressure);
  --five.inputs;
  const nn::NetModel paper = nn::new_net(nn::NetRole::pressure, five, nn::default_cutoff(nn::NetRole::pressure), 1);
  ASSERT_EQ(paper.inputs.size(), 5u);
  EXPECT_EQ(paper.inputs.back(), "fluid");
  EXPECT_FALSE(nn::reads_divergence(paper));
  EXPECT_TRUE(nn::accepts_inputs(nn::NetRole::pressure, paper.inputs));
  EXPECT_FALSE(nn::accepts_inputs(nn::NetRole::advection, {"vx", "vy", "vz", "fluid", "gx", "gy", "gz"}));
  nn::NetworkConfig four = five;
  --four.inputs;
  EXPECT_THROW(nn::new_net(nn::NetRole::pressure, four, 1.705f, 1), Error);
  // Seven: w_sum after div_dt.
  nn::NetworkConfig seven = nn::default_config(nn::NetRole::pressure);
  ++seven.inputs;
  const nn::NetModel weighted = nn::new_net(nn::NetRole::pressure, seven, 3.1f, 1);
  ASSERT_EQ(weighted.inputs.size(), 7u);
  EXPECT_EQ(weighted.inputs.back(), "w_sum");
  EXPECT_TRUE(nn::reads_divergence(weighted));
  EXPECT_TRUE(nn::reads_weight_sum(weighted));
  EXPECT_FALSE(nn::reads_weight_sum(full));
  EXPECT_TRUE(nn::accepts_inputs(nn::NetRole::pressure, weighted.inputs));
  EXPECT_FALSE(nn::accepts_inputs(nn::NetRole::pressure, {"vx", "vy", "vz", "eta", "fluid", "w_sum"}));
  ++seven.inputs;
  EXPECT_THROW(nn::new_net(nn::NetRole::pressure, seven, 1.705f, 1), Error);

  nn::FgnModel m = test::untrained_model(0.05f, 3);
  m.pressure = paper;
  const std::string path = temp_path("fgn_model_five_pressure_features.h5");
  nn::save_model(path, m, true);
  const nn::FgnModel r = nn::load_model(path);
  EXPECT_EQ(r.net(nn::NetRole::pressure).inputs, paper.inputs);
  EXPECT_EQ(r.net(nn::NetRole::pressure).parameters, paper.parameters);
  // A feature list this build does not compute.
  m.pressure->inputs.back() = "temperature";
  nn::save_model(path, m, true);
  try {
    (void)nn::load_model(path);
    ADD_FAILURE() << "a pressure net reading 'temperature' loaded";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("temperature"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << e.what();
  }
}

// The pressure features of a node: its particle's velocity, η = n/n0, the fluid flag and dt·⟨∇·u⟩,
// standardised; five columns without a divergence.
TEST(FgnFeatures, PressureFeaturesReadTheNodesParticles) {
  const std::uint32_t node_particle[2] = {2, 0};
  const Vec3 v[3] = {{1, 2, 3}, {0, 0, 0}, {-1, 0.5f, 4}};
  const float n[3] = {10, 0, 12};
  const ParticleKind kind[3] = {ParticleKind::wall, ParticleKind::fluid, ParticleKind::fluid};
  const float div[3] = {-3, 0, 5};
  detail::features::Standardizer s;
  for (int c = 0; c < 6; ++c) {
    s.mean[c] = 0.5f * c;
    s.std[c] = 2.f;
    s.inv_std[c] = 0.5f;
  }
  float out[12];
  for (std::uint32_t k = 0; k < 2; ++k)
    detail::features::PressureFeaturesOp{node_particle, v, n, kind, div, 0.1f, 0.002f, s, out}(k);
  const float want[12] = {-1, 0.5f, 4, 1.2f, 1, 0.01f, 1, 2, 3, 1, 0, -0.006f};
  for (int c = 0; c < 12; ++c) EXPECT_FLOAT_EQ(out[c], (want[c] - 0.5f * (c % 6)) * 0.5f) << c;
  for (std::uint32_t k = 0; k < 2; ++k)
    detail::features::PressureFeaturesOp{node_particle, v, n, kind, nullptr, 0.1f, 0.002f, s, out}(k);
  for (int c = 0; c < 10; ++c) EXPECT_FLOAT_EQ(out[c], (want[(c / 5) * 6 + c % 5] - 0.5f * (c % 5)) * 0.5f) << c;
  // The seventh column: the node's weight sum (indexed by node, not particle).
  const float wsum[2] = {7, 9};
  s.mean[6] = 3;
  s.std[6] = 2;
  s.inv_std[6] = 0.5f;
  float out7[14];
  for (std::uint32_t k = 0; k < 2; ++k)
    detail::features::PressureFeaturesOp{node_particle, v, n, kind, div, 0.1f, 0.002f, s, out7, wsum}(k);
  for (int c = 0; c < 14; ++c) {
    const float w = c % 7 == 6 ? wsum[c / 7] : want[(c / 7) * 6 + c % 7];
    EXPECT_FLOAT_EQ(out7[c], (w - 0.5f * (c % 7)) * 0.5f) << c;
  }
}

// The weight sum of each node is the sum of its in-edges' kernel weights; 0 without in-edges.
TEST(FgnFeatures, WeightSumAddsTheInEdgesWeights) {
  const std::uint32_t offsets[4] = {0, 2, 2, 5};
  const float weight[5] = {0.5f, 1.25f, 2, 3, 0.125f};
  float out[3] = {-1, -1, -1};
  for (std::uint32_t k = 0; k < 3; ++k) detail::features::WeightSumOp{offsets, weight, out}(k);
  EXPECT_FLOAT_EQ(out[0], 1.75f);
  EXPECT_FLOAT_EQ(out[1], 0.f);
  EXPECT_FLOAT_EQ(out[2], 5.125f);
}

// The predicted pressure, de-standardised, scaled by dt_m/dt and clamped at 0, lands on its particle.
TEST(FgnStep, ScatterPressureScalesByTheTrainingStep) {
  const float prediction[3] = {1.f, -3.f, 0.5f};
  const std::uint32_t node_particle[3] = {2, 0, 1};
  detail::features::Standardizer s;
  s.mean[0] = 100.f;
  s.std[0] = 40.f;
  for (float scale : {1.f, 0.5f}) {
    float p[6] = {-1, -1, -1, -1, -1, -1};
    for (std::uint32_t k = 0; k < 3; ++k)
      detail::fgn_step::ScatterPressureOp{prediction, node_particle, s, scale, 3, p}(k);
    EXPECT_FLOAT_EQ(p[5], scale * 140.f);
    EXPECT_FLOAT_EQ(p[3], 0.f);  // 100 − 120 < 0 is clamped
    EXPECT_FLOAT_EQ(p[4], scale * 120.f);
    EXPECT_FLOAT_EQ(p[0], -1.f);  // before `first`: untouched
  }
}

TEST(FgnTraining, LowersTheLossAndResumesFromACheckpoint) {
  const TrainingData data = load_training_data({test::small_tank_labels()});
  ASSERT_EQ(data.frames(), 40u);
  Context ctx(Backend::cpu);
  // The pressure net with and without its divergence feature.
  for (int variant = 0; variant < 3; ++variant) {
    const nn::NetRole role = variant == 0 ? nn::NetRole::advection : nn::NetRole::pressure;
    TrainSettings st;
    st.role = role;
    st.config = nn::default_config(role);
    if (variant == 2) --st.config.inputs;
    st.epochs = 4;
    st.learning_rate = 3e-3;
    st.lr_step_epochs = 10;
    st.holdout = 0.2;
    st.seed = 5;
    std::vector<EpochReport> reps;
    const nn::NetModel full = train_network(ctx, data, st, [&](const EpochReport& r) { reps.push_back(r); });
    ASSERT_EQ(reps.size(), 4u);
    EXPECT_LT(reps.back().train_loss, 0.5 * reps.front().train_loss) << nn::to_string(role);
    EXPECT_TRUE(std::isfinite(reps.back().holdout_loss));
    // Two epochs with a checkpoint, then a resumed run to four: the same network.
    st.checkpoint = temp_path(std::string("fgn_train_") + nn::to_string(role) + std::to_string(variant) + ".ckpt");
    st.epochs = 2;
    train_network(ctx, data, st, nullptr);
    st.epochs = 4;
    st.resume = true;
    std::vector<EpochReport> resumed;
    const nn::NetModel cont = train_network(ctx, data, st, [&](const EpochReport& r) { resumed.push_back(r); });
    ASSERT_EQ(resumed.size(), 2u);
    EXPECT_EQ(resumed.front().epoch, 3);
    ASSERT_EQ(cont.parameters.size(), full.parameters.size());
    double diff = 0, ref = 0;
    for (std::size_t i = 0; i < full.parameters.size(); ++i) {
      diff = std::max(diff, static_cast<double>(std::abs(cont.parameters[i] - full.parameters[i])));
      ref = std::max(ref, static_cast<double>(std::abs(full.parameters[i])));
    }
    EXPECT_LE(diff, 1e-5 * ref) << nn::to_string(role);
    // The evaluation reports the same loss as training does on the held-out frames.
    const auto errs = evaluate_network(ctx, data, full, data.l0, 0.8, 1.0);
    ASSERT_EQ(errs.size(), 8u);
    double mean = 0;
    for (const auto& e : errs) {
      mean += e.loss / 8.0;
      EXPECT_GT(e.rows, 0u);
      EXPECT_TRUE(std::isfinite(e.nmae));
    }
    EXPECT_NEAR(mean, reps.back().holdout_loss, 1e-6 * (1 + mean));
    if (role == nn::NetRole::pressure) {
      for (const auto& e : errs) {
        EXPECT_LT(e.label_tolerance, 1e-3);  // the labels solve their pressure equation
        EXPECT_GT(e.tolerance, e.label_tolerance);
        EXPECT_TRUE(std::isfinite(e.tolerance));
      }
    }
  }
}

// Pressure-net training on the small scene's labels: the default architecture at 2.5 l0, the last
// 20 % of the frames held out.
TrainSettings small_pressure_settings(int epochs, std::uint64_t seed) {
  TrainSettings st;
  st.role = nn::NetRole::pressure;
  st.config = nn::default_config(st.role);
  st.cutoff_l0 = 2.5f;
  st.epochs = epochs;
  st.holdout = 0.2;
  st.seed = seed;
  return st;
}

// A six-feature pressure net widened to read w_sum predicts what it did (the new encoder column is
// zero) whatever the new feature's standardisation; fine-tuning it standardises that feature on the
// data and keeps the others'.
TEST(FgnTraining, WidenedPressureNetStartsFromTheNarrowNet) {
  const TrainingData data = load_training_data({test::small_tank_labels()});
  Context ctx(Backend::cpu);
  const TrainSettings st = small_pressure_settings(1, 3);
  const nn::NetModel six = train_network(ctx, data, st, nullptr);
  nn::NetModel wide = nn::with_weight_sum(six);
  ASSERT_EQ(wide.inputs, nn::pressure_input_names(7));
  ASSERT_EQ(wide.parameters.size(), nn::make_layout(wide.config).parameter_count);
  wide.input_mean.back() = 40.f;
  wide.input_std.back() = 3.f;
  const auto a = evaluate_network(ctx, data, six, data.l0, 0.0, 1.0, 6);
  const auto b = evaluate_network(ctx, data, wide, data.l0, 0.0, 1.0, 6);
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t f = 0; f < a.size(); ++f) EXPECT_NEAR(b[f].loss, a[f].loss, 1e-5 * (1 + a[f].loss)) << f;
  EXPECT_THROW(nn::with_weight_sum(wide), Error);  // seven features already

  TrainSettings ft = st;
  ft.init = &six;
  ft.add_weight_sum = true;
  ft.learning_rate = 1e-4;
  const nn::NetModel tuned = train_network(ctx, data, ft, nullptr);
  ASSERT_EQ(tuned.inputs.size(), 7u);
  EXPECT_TRUE(nn::reads_weight_sum(tuned));
  for (std::size_t c = 0; c < 6; ++c) {
    EXPECT_EQ(tuned.input_mean[c], six.input_mean[c]) << c;
    EXPECT_EQ(tuned.input_std[c], six.input_std[c]) << c;
  }
  EXPECT_GT(tuned.input_mean.back(), 1.f);  // a sum of kernel weights at 2.5 l0 on the data
  EXPECT_NE(tuned.input_std.back(), 1.f);
  EXPECT_NE(tuned.training.find("widened to read w_sum"), std::string::npos) << tuned.training;
}

TEST(FgnTraining, FineTuningStartsFromTheGivenNet) {
  const TrainingData data = load_training_data({test::small_tank_labels()});
  Context ctx(Backend::cpu);
  TrainSettings st = small_pressure_settings(3, 5);
  st.learning_rate = 3e-3;
  std::vector<EpochReport> first;
  const nn::NetModel trained = train_network(ctx, data, st, [&](const EpochReport& r) { first.push_back(r); });
  // Fine-tuning: the settings' architecture and cutoff give way to the net's, whose standardisation is
  // kept; the first epoch starts where the trained net left off, far below a fresh net's first epoch.
  TrainSettings ft = st;
  ft.init = &trained;
  ft.config.layers = 1;
  ft.cutoff_l0 = 0.f;
  ft.epochs = 1;
  ft.learning_rate = 1e-4;
  std::vector<EpochReport> tuned;
  const nn::NetModel again = train_network(ctx, data, ft, [&](const EpochReport& r) { tuned.push_back(r); });
  ASSERT_EQ(tuned.size(), 1u);
  EXPECT_EQ(again.config.layers, trained.config.layers);
  EXPECT_EQ(again.cutoff_l0, 2.5f);
  EXPECT_EQ(again.input_mean, trained.input_mean);
  EXPECT_EQ(again.output_std, trained.output_std);
  EXPECT_NE(again.parameters, trained.parameters);
  EXPECT_LT(tuned[0].train_loss, 0.5 * first[0].train_loss);
  EXPECT_LT(tuned[0].holdout_loss, 1.5 * first.back().holdout_loss);
  EXPECT_NE(again.training.find("fine-tuned from"), std::string::npos);
  // A net of another role is refused.
  ft.role = nn::NetRole::advection;
  EXPECT_THROW(train_network(ctx, data, ft, nullptr), Error);
}

// The shipped models on labels they never saw (the small scene): the accurate model's pressure net
// solves the frames' pressure equations far better than the default's, and both models roll out.
TEST(ShippedModels, AccurateModelSolvesThePressureEquationBetter) {
  const TrainingData data = load_training_data({test::small_tank_labels()});
  const Scene scene = test::small_tank();
  Context ctx(Backend::cpu);
  double tol[2] = {0, 0};
  const char* paths[2] = {"models/fgn_default.h5", "models/fgn_accurate.h5"};
  for (int m = 0; m < 2; ++m) {
    const nn::FgnModel model = nn::load_model(test::source_path(paths[m]));
    const auto errs = evaluate_network(ctx, data, model.net(nn::NetRole::pressure), data.l0, 0.25, 1.0, 10);
    ASSERT_EQ(errs.size(), 10u);
    for (const auto& e : errs) tol[m] += e.tolerance / static_cast<double>(errs.size());
    FgnSolver solver(ctx, scene, build_particles(scene), model, paths[m]);
    for (int s = 0; s < 100; ++s) solver.step();
    EXPECT_EQ(solver.last_stats().removed, 0u) << paths[m];
  }
  EXPECT_LT(tol[1], 0.5 * tol[0]) << "default " << tol[0] << ", accurate " << tol[1];
  EXPECT_LT(tol[1], 0.15);
  std::printf("pressure tolerance on the small scene: default %.4f, accurate %.4f\n", tol[0], tol[1]);
}

// Runs the small scene with an FGN model for `steps` steps; returns the fluid positions by id.
std::vector<Vec3> rollout(Backend backend, const nn::FgnModel& model, int steps, bool fused = false) {
  const Scene scene = test::small_tank();
  const HostParticles initial = build_particles(scene);
  Context ctx(backend);
  FgnSolver solver(ctx, scene, initial, model, "test model");
  solver.set_fused_inference(fused);
  EXPECT_EQ(solver.fused_inference(), fused && backend == Backend::cuda);
  for (int s = 0; s < steps; ++s) solver.step();
  const ParticleSet& ps = solver.particles();
  const auto x = ps.position.to_host();
  const auto id = ps.id.to_host();
  std::vector<Vec3> by_id(initial.size());
  for (std::size_t i = ps.fluid_begin(); i < ps.size(); ++i) by_id.at(id[i]) = x[i];
  EXPECT_EQ(ps.fluid_count(), initial.counts().fluid);
  EXPECT_EQ(solver.steps_taken(), steps);
  return by_id;
}

// A solver given other particles (reset_particles) steps exactly as a new solver built on them.
TEST(FgnSolver, ResetParticlesStepsAsANewSolver) {
  const nn::FgnModel m = test::untrained_model(0.05f, 11);
  const Scene scene = test::small_tank();
  const HostParticles initial = build_particles(scene);
  Context ctx(Backend::cpu);
  FgnSolver first(ctx, scene, initial, m, "test model");
  for (int k = 0; k < 5; ++k) first.step();
  // Other particles: the state after 5 steps less a few fluid particles.
  HostParticles moved = first.particles().to_host();
  for (int k = 0; k < 3; ++k) {
    moved.position.pop_back();
    moved.velocity.pop_back();
    moved.kind.pop_back();
  }
  FgnSolver fresh(ctx, scene, moved, m, "test model", &first.lattice());
  first.reset_particles(moved, 0);
  EXPECT_EQ(first.steps_taken(), 0);
  for (int k = 0; k < 3; ++k) {
    fresh.step();
    first.step();
  }
  const HostParticles a = fresh.particles().to_host(), b = first.particles().to_host();
  EXPECT_EQ(a.position, b.position);
  EXPECT_EQ(a.velocity, b.velocity);
}

TEST(FgnSolver, RolloutFallsUnderGravityOnTheCpu) {
  const nn::FgnModel m = test::untrained_model(0.05f, 11);
  const Scene scene = test::small_tank();
  const HostParticles initial = build_particles(scene);
  const auto x = rollout(Backend::cpu, m, 30);
  double dz = 0;
  std::size_t n = 0;
  for (std::size_t i = 0; i < initial.size(); ++i) {
    if (initial.kind[i] != ParticleKind::fluid) continue;
    ASSERT_TRUE(std::isfinite(x[i].x) && std::isfinite(x[i].y) && std::isfinite(x[i].z));
    dz += x[i].z - initial.position[i].z;
    ++n;
  }
  // The falling block drops about g t²/2 = 1.8 cm in 0.06 s; the column barely moves.
  EXPECT_LT(dz / static_cast<double>(n), -1e-3);
}

// The untrained model with the advection and pressure nets' message function replaced (paper
// Table 3; fresh weights of the same seed), its pressures about 1 kPa, so that the pressure net
// moves the particles visibly in a few steps.
nn::FgnModel model_with_message(nn::NetworkConfig::Message message) {
  nn::FgnModel m = test::untrained_model(0.05f, 11);
  for (nn::NetRole r : {nn::NetRole::advection, nn::NetRole::pressure}) {
    nn::NetworkConfig c = nn::default_config(r);
    c.message = message;
    m.slot(r) = nn::new_net(r, c, nn::default_cutoff(r), 11);
    for (float& sd : m.slot(r)->output_std) sd = r == nn::NetRole::pressure ? 300.f : 1e-3f;
  }
  m.slot(nn::NetRole::pressure)->output_mean[0] = 1000.f;  // positive pressures (negative ones are clamped to 0)
  return m;
}

// A model of each message function drives the simulator; they are different functions.
TEST(FgnSolver, StepsWithEveryMessageFunction) {
  const auto kernel = rollout(Backend::cpu, model_with_message(nn::NetworkConfig::Message::kernel), 20);
  for (const auto m : {nn::NetworkConfig::Message::mean, nn::NetworkConfig::Message::gcn,
                       nn::NetworkConfig::Message::gn}) {
    SCOPED_TRACE(nn::to_string(m));
    const auto x = rollout(Backend::cpu, model_with_message(m), 20);
    double differ = 0;
    for (std::size_t i = 0; i < x.size(); ++i) {
      ASSERT_TRUE(std::isfinite(x[i].x) && std::isfinite(x[i].y) && std::isfinite(x[i].z));
      differ = std::max(differ, static_cast<double>(norm(x[i] - kernel[i])));
    }
    EXPECT_GT(differ, 1e-7);  // mean 4e-7 m, gcn 5e-6 m, gn 4e-4 m from the kernel's
  }
}

TEST(FgnSolverCuda, MessageFunctionsAgreeWithCpu) {
  FGN_REQUIRE_CUDA();
  for (const auto m : {nn::NetworkConfig::Message::mean, nn::NetworkConfig::Message::gcn,
                       nn::NetworkConfig::Message::gn}) {
    const nn::FgnModel model = model_with_message(m);
    const auto a = rollout(Backend::cpu, model, 10), b = rollout(Backend::cuda, model, 10);
    ASSERT_EQ(a.size(), b.size());
    double worst = 0;
    for (std::size_t i = 0; i < a.size(); ++i) worst = std::max(worst, static_cast<double>(norm(a[i] - b[i])));
    EXPECT_LT(worst, 1e-4) << nn::to_string(m);
  }
}

TEST(FgnSolverCuda, StepsAgreeWithCpu) {
  FGN_REQUIRE_CUDA();
  nn::FgnModel m = test::untrained_model(0.05f, 11);
  for (int steps : {1, 10, -10, 20}) {
    if (steps < 0 || steps == 20) {  // a pressure net of the five features without dt·div u, then of seven
      nn::NetworkConfig config = nn::default_config(nn::NetRole::pressure);
      config.inputs += steps < 0 ? -1 : 1;
      m.pressure = nn::new_net(nn::NetRole::pressure, config, nn::default_cutoff(nn::NetRole::pressure), 11);
      for (float& sd : m.pressure->output_std) sd = 1e-3f;
      if (steps == 20) m.pressure->input_std.back() = 10.f;  // w_sum is of order 10 on this lattice
      steps = steps < 0 ? -steps : 10;
    }
    const auto a = rollout(Backend::cpu, m, steps);
    for (bool fused : {false, true}) {
      const auto b = rollout(Backend::cuda, m, steps, fused);
      ASSERT_EQ(a.size(), b.size());
      double worst = 0;
      for (std::size_t i = 0; i < a.size(); ++i) worst = std::max(worst, static_cast<double>(norm(a[i] - b[i])));
      EXPECT_LT(worst, 1e-5 * steps) << steps << " steps, fused " << fused;
    }
  }
}

}  // namespace
}  // namespace fgn

namespace fgn {
namespace {

// A collision net with outputs of 10 m/s per pair throws the falling block apart: without the guard
// the run stops with the state of before the bad step; with it, it goes on at solver.max_speed.
TEST(FgnSolver, GuardSlowsRunawayParticlesInsteadOfStopping) {
  nn::FgnModel m = test::untrained_model(0.05f, 11);
  for (float& s : m.slot(nn::NetRole::collision)->output_std) s = 10.f;
  Scene scene = test::small_tank();
  scene.solver.max_speed = 2.f;
  const HostParticles initial = build_particles(scene);
  Context ctx(Backend::cpu);
  {
    FgnSolver solver(ctx, scene, initial, m, "test model");
    bool stopped = false;
    for (int s = 0; s < 40 && !stopped; ++s) {
      try {
        solver.step();
      } catch (const SimulationError& e) {
        stopped = true;
        EXPECT_NE(std::string(e.what()).find("solver.max_speed"), std::string::npos) << e.what();
      }
    }
    EXPECT_TRUE(stopped);
  }
  FgnSolver solver(ctx, scene, initial, m, "test model");
  solver.set_guard(true);
  std::uint64_t clamped = 0;
  for (int s = 0; s < 40; ++s) {
    solver.step();
    clamped += solver.last_stats().clamped;
  }
  EXPECT_GT(clamped, 0u);
  const auto u = solver.particles().velocity.to_host();
  for (std::size_t i = solver.particles().fluid_begin(); i < u.size(); ++i) EXPECT_LE(norm(u[i]), 2.f * (1 + 1e-5f));
}

TEST(MpsSolver, GuardClampsATooLargeTimeStep) {
  // dt = 20 ms is far beyond the dam collapse's stability limit; the guard keeps the run going.
  Scene scene = test::small_tank();
  scene.physics.dt = 0.02f;
  scene.solver.max_speed = 3.f;
  const HostParticles initial = build_particles(scene);
  Context ctx(Backend::cpu);
  MpsSolver solver(ctx, scene, initial);
  solver.set_guard(true);
  std::uint64_t clamped = 0;
  for (int s = 0; s < 30; ++s) {
    solver.step();
    clamped += solver.last_stats().clamped;
  }
  EXPECT_GT(clamped, 0u);
  const auto u = solver.particles().velocity.to_host();
  for (std::size_t i = solver.particles().fluid_begin(); i < u.size(); ++i) EXPECT_LE(norm(u[i]), 3.f * (1 + 1e-5f));
}

}  // namespace
}  // namespace fgn
