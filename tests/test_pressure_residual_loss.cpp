// The pressure-equation term of the pressure net's loss (TrainSettings::residual_weight): the
// assembled equation is symmetric on its unknowns and its relative residual behaves as it must under
// scaling, the gradient of ‖A p − b‖²/‖b‖² and of the training term against central finite
// differences, the training term (PressureEquationBuffers) against the host products, and training
// with the term against training without it; on the GPU, the assembly, the term and training against
// the CPU.
#include <gtest/gtest.h>

#include <algorithm>
#include <cfloat>
#include <cmath>
#include <cstdio>
#include <map>
#include <random>
#include <utility>

#include "fgn/buffer.hpp"
#include "fgn/context.hpp"
#include "fgn/dataset.hpp"
#include "fgn/detail/mps_ops.hpp"
#include "fgn/error.hpp"
#include "fgn/evaluation.hpp"
#include "fgn/label_recorder.hpp"
#include "fgn/mps.hpp"
#include "fgn/scene.hpp"
#include "fgn/training.hpp"
#include "test_fgn_util.hpp"
#include "test_util.hpp"

namespace fgn {
namespace {

using test::temp_path;

// The state (x**, u**) of an MPS step of the tank and the unclamped pressure solution, per particle.
struct PressureFrame {
  Scene scene;
  LatticeConstants lattice;
  HostParticles state;
  std::vector<float> p;
};

const PressureFrame& tank_frame() {
  static const PressureFrame frame = [] {
    PressureFrame fr;
    fr.scene = test::small_tank();
    fr.scene.solver.mps.cg_tolerance = 1e-7;
    const HostParticles init = build_particles(fr.scene);
    Context ctx(Backend::cpu);
    MpsSolver solver(ctx, fr.scene, init);
    struct Capture : MpsObserver {
      PressureFrame* out;
      std::size_t nd = 0;
      void on_advection(std::int64_t, const ParticleSet&, Span<const Vec3>) override {}
      void on_collision(std::int64_t, const ParticleSet&, Span<const Vec3>) override {}
      void on_pressure(std::int64_t, const ParticleSet& ps, Span<const double> solution) override {
        const auto x = ps.position.to_host(), v = ps.velocity.to_host();
        const auto k = ps.kind.to_host();
        out->state = HostParticles{};
        for (std::size_t i = 0; i < x.size(); ++i) out->state.push_back(x[i], v[i], k[i]);
        out->p.assign(nd, 0.f);
        for (double s : solution) out->p.push_back(static_cast<float>(s));
      }
    } cap;
    cap.out = &fr;
    cap.nd = init.counts().dummy;
    solver.set_observer(&cap);
    for (int s = 0; s < 30; ++s) solver.step();
    fr.lattice = solver.lattice();
    return fr;
  }();
  return frame;
}

TEST(PressureEquation, IsSymmetricOnItsUnknownsAndScalesAsItMust) {
  const PressureFrame& fr = tank_frame();
  const PressureEquation eq = assemble_pressure_equation(fr.scene, fr.lattice, fr.state);
  ASSERT_GT(eq.unknowns(), 100u);
  // A_ij = A_ji, bit for bit: both rows evaluate w at the same distance.
  std::map<std::pair<std::uint32_t, std::uint32_t>, float> entries;
  for (std::uint32_t r = 0; r < eq.rows(); ++r)
    for (std::uint32_t k = eq.offsets[r]; k < eq.offsets[r] + eq.row_len[r]; ++k) {
      EXPECT_TRUE(eq.unknown[r] && eq.unknown[eq.cols[k]]);
      entries[{r, eq.cols[k]}] = eq.vals[k];
    }
  ASSERT_GT(entries.size(), 10 * eq.unknowns());
  for (const auto& [rc, v] : entries) {
    const auto t = entries.find({rc.second, rc.first});
    ASSERT_NE(t, entries.end()) << rc.first << ", " << rc.second;
    EXPECT_EQ(t->second, v);
  }
  // The solution solves its equation; s p leaves ‖(s − 1) b + s (A p − b)‖, so its relative residual
  // is |s − 1| up to s times the solution's own.
  const double label = eq.residual({fr.p.data(), fr.p.size()}).relative();
  EXPECT_LT(label, 1e-4);  // CG tolerance 1e-7, then the rounding of the solution to float
  EXPECT_DOUBLE_EQ(pressure_equation_residual(fr.scene, fr.lattice, fr.state, {fr.p.data(), fr.p.size()}).relative(),
                   label);
  for (double s : {0.9, 0.99, 1.05, 2.0}) {
    std::vector<float> scaled(fr.p.size());
    for (std::size_t i = 0; i < scaled.size(); ++i) scaled[i] = static_cast<float>(s * fr.p[i]);
    const double tol = eq.residual({scaled.data(), scaled.size()}).relative();
    // (The scaled pressure is rounded to float again: one more label's worth of rounding.)
    EXPECT_NEAR(tol, std::abs(s - 1), (s + 1) * label + 1e-6) << "s = " << s;
  }
}

TEST(PressureEquation, GradientOfTheRelativeResidualMatchesFiniteDifferences) {
  const PressureFrame& fr = tank_frame();
  const PressureEquation eq = assemble_pressure_equation(fr.scene, fr.lattice, fr.state);
  const std::size_t n = eq.rows();
  // A pressure near the solution (1 % relative noise) and one far from it.
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0.0, 1.0);
  std::vector<double> label(n), grad(n);
  for (std::size_t r = 0; r < n; ++r) label[r] = eq.unknown[r] ? fr.p[eq.first + r] : 0.0;
  for (double sigma : {0.01, 0.5}) {
    std::vector<double> x(n);
    for (std::size_t r = 0; r < n; ++r) x[r] = label[r] * (1 + sigma * noise(rng)) + 10 * sigma * noise(rng);
    const double value = eq.relative_residual_squared(x.data(), grad.data());
    ASSERT_GT(value, 0.0);
    double gmax = 0;
    for (std::size_t r = 0; r < n; ++r) {
      if (!eq.unknown[r]) {
        EXPECT_EQ(grad[r], 0.0);
      }
      gmax = std::max(gmax, std::abs(grad[r]));
    }
    // R is quadratic: central differences are exact up to rounding.
    for (std::size_t r = 0; r < n; r += std::max<std::size_t>(1, n / 60)) {
      if (!eq.unknown[r]) continue;
      const double h = 1.0;  // Pa (the pressures are hundreds to thousands of Pa)
      std::vector<double> xp = x, xm = x;
      xp[r] += h;
      xm[r] -= h;
      const double fd = (eq.relative_residual_squared(xp.data()) - eq.relative_residual_squared(xm.data())) / (2 * h);
      EXPECT_NEAR(grad[r], fd, 1e-7 * gmax + 1e-9 * value) << "row " << r << ", sigma " << sigma;
    }
  }
  // Values off the unknowns are not read.
  std::vector<double> x = label;
  const double base = eq.relative_residual_squared(x.data());
  for (std::size_t r = 0; r < n; ++r)
    if (!eq.unknown[r]) x[r] = 1e6;
  EXPECT_EQ(eq.relative_residual_squared(x.data()), base);
}

// Network outputs (standardised, float) for the unknowns of `eq` in a shuffled node order, plus a node
// on a free-surface particle (no gradient) and an unknown without a node (p̂ = 0).
struct NodeOutputs {
  std::vector<std::uint32_t> nodes;
  std::vector<float> out;
  std::uint32_t surface = 0;  // the free-surface node's particle
  std::uint32_t missing = 0;  // the unknown without a node
};

NodeOutputs node_outputs(const PressureEquation& eq, const std::vector<float>& p, float mean, float sd) {
  NodeOutputs no;
  bool skipped = false;
  for (std::uint32_t r = 0; r < eq.rows(); ++r) {
    if (eq.unknown[r]) {
      if (!skipped) {
        skipped = true;
        no.missing = eq.first + r;
      } else {
        no.nodes.push_back(eq.first + r);
      }
    } else {
      no.surface = eq.first + r;
    }
  }
  no.nodes.push_back(no.surface);
  std::mt19937 rng(7);
  std::shuffle(no.nodes.begin(), no.nodes.end(), rng);
  std::normal_distribution<float> noise(0.f, 0.02f);
  no.out.resize(no.nodes.size());
  for (std::size_t k = 0; k < no.nodes.size(); ++k) no.out[k] = (p[no.nodes[k]] - mean) / sd + noise(rng);
  return no;
}

// The training term on a backend: the equation assembled there, the nodes, outputs and gradient in its memory.
struct TermOn {
  Context ctx;
  PressureEquationBuffers eq;
  Buffer<std::uint32_t> nodes;
  Buffer<float> out, dout;
  TermOn(Backend b, const PressureFrame& fr, const NodeOutputs& no)
      : ctx(b), eq(ctx), nodes(Buffer<std::uint32_t>::from_host(no.nodes, ctx.space())),
        out(Buffer<float>::from_host(no.out, ctx.space())), dout(ctx.space()) {
    eq.assemble(fr.scene, fr.lattice, fr.state);
  }
  // R for the outputs o; with `grad` (its starting values), α dR/dout is added to it.
  double term(const std::vector<float>& o, float mean, float sd, double alpha, std::vector<float>* grad) {
    out.copy_from_host(o.data(), o.size());
    if (grad) dout.copy_from_host(grad->data(), grad->size());
    const double r = eq.residual_term(nodes.view(), out.data(), mean, sd, alpha, grad ? dout.data() : nullptr);
    if (grad) *grad = dout.to_host();
    return r;
  }
};

// The tank frame's equation and network outputs near its solution, for the training term's tests.
class PressureTrainingTerm : public ::testing::Test {
 protected:
  const PressureFrame& fr = tank_frame();
  const PressureEquation eq = assemble_pressure_equation(fr.scene, fr.lattice, fr.state);
  const float mean = 800.f, sd = 600.f;
  const NodeOutputs no = node_outputs(eq, fr.p, mean, sd);
};
class PressureTrainingTermCuda : public PressureTrainingTerm {};

TEST_F(PressureTrainingTerm, IsTheRelativeResidualOfTheScatteredPressures) {
  TermOn cpu(Backend::cpu, fr, no);
  // The buffers hold the equation assemble_pressure_equation returns.
  const PressureEquation copy = cpu.eq.to_host();
  EXPECT_EQ(copy.first, eq.first);
  EXPECT_EQ(copy.offsets, eq.offsets);
  EXPECT_EQ(copy.row_len, eq.row_len);
  for (std::uint32_t r = 0; r < eq.rows(); ++r)  // the entries of each row (the gaps between rows are unused)
    for (std::uint32_t k = eq.offsets[r]; k < eq.offsets[r] + eq.row_len[r]; ++k) {
      EXPECT_EQ(copy.cols[k], eq.cols[k]);
      EXPECT_EQ(copy.vals[k], eq.vals[k]);
    }
  EXPECT_EQ(copy.diag, eq.diag);
  EXPECT_EQ(copy.b, eq.b);
  // R and its gradient are PressureEquation::relative_residual_squared of p̂ on the solver rows (the
  // host products, which do not rely on the symmetry), chained through p̂ = out · sd + mean.
  std::vector<double> x(eq.rows(), 0.0), grad(eq.rows());
  for (std::size_t k = 0; k < no.nodes.size(); ++k) {
    const std::uint32_t r = no.nodes[k] - eq.first;
    if (eq.unknown[r]) x[r] = static_cast<double>(no.out[k]) * sd + mean;
  }
  const double reference = eq.relative_residual_squared(x.data(), grad.data());
  const double alpha = 0.5;
  std::vector<float> dout(no.nodes.size(), 0.f);
  const double value = cpu.term(no.out, mean, sd, alpha, &dout);
  EXPECT_NEAR(value, reference, 1e-12 * reference);
  double gmax = 0;
  for (double g : grad) gmax = std::max(gmax, std::abs(g) * alpha * sd);
  ASSERT_GT(gmax, 0.0);
  for (std::size_t k = 0; k < no.nodes.size(); ++k) {
    const std::uint32_t r = no.nodes[k] - eq.first;
    EXPECT_NEAR(dout[k], alpha * grad[r] * sd, 1e-6 * gmax) << "node " << k;
  }
}

TEST_F(PressureTrainingTerm, GradientMatchesFiniteDifferencesOfTheOutputs) {
  TermOn cpu(Backend::cpu, fr, no);
  const double alpha = 0.5;
  std::vector<float> dout(no.nodes.size(), 0.f), added(no.nodes.size(), 0.25f);
  const double value = cpu.term(no.out, mean, sd, alpha, &dout);
  EXPECT_GT(value, 0.0);
  const auto term = [&](const std::vector<float>& o) { return cpu.term(o, mean, sd, alpha, nullptr); };
  EXPECT_EQ(term(no.out), value);
  // The term adds to the gradient already there (the MSE's).
  cpu.term(no.out, mean, sd, alpha, &added);
  for (std::size_t k = 0; k < no.nodes.size(); ++k) EXPECT_EQ(added[k], 0.25f + dout[k]);
  double gmax = 0;
  for (float d : dout) gmax = std::max(gmax, std::abs(static_cast<double>(d)));
  ASSERT_GT(gmax, 0.0);
  for (std::size_t k = 0; k < no.nodes.size(); ++k) {
    if (no.nodes[k] == no.surface) {
      EXPECT_EQ(dout[k], 0.f);
      continue;
    }
    if (k % 7 != 0) continue;
    std::vector<float> op = no.out, om = no.out;
    op[k] += 0.01f;
    om[k] -= 0.01f;
    // The actual (float-rounded) step; R is quadratic, so the difference quotient is exact up to rounding.
    const double step = static_cast<double>(op[k]) - static_cast<double>(om[k]);
    const double fd = alpha * (term(op) - term(om)) / step;
    EXPECT_NEAR(static_cast<double>(dout[k]), fd, 1e-5 * gmax) << "node " << k;
  }
}

TEST_F(PressureTrainingTermCuda, AssemblyAndTermAgreeWithCpu) {
  FGN_REQUIRE_CUDA();
  TermOn cpu(Backend::cpu, fr, no), gpu(Backend::cuda, fr, no);
  // The same rows: each row's entries as a set (the searches may list neighbours in another order).
  const PressureEquation g = gpu.eq.to_host();
  ASSERT_EQ(g.rows(), eq.rows());
  EXPECT_EQ(g.unknown, eq.unknown);
  // b_r = γ ρ/dt² (n_r − n0)/n0 − (1 − γ) ρ/dt ⟨∇·u⟩_r is a small difference of float sums over the
  // row's neighbours, which the two searches list in different orders: the backends agree to a few
  // float roundings of n_r ≈ n0 (each worth about γ ρ/dt² · ε), not to a few roundings of b_r.
  const detail::mps::Coefficients mps = detail::mps::make_coefficients(fr.scene, fr.lattice);
  const double b_rounding = 8.0 * FLT_EPSILON * mps.gamma * mps.rho / (static_cast<double>(mps.dt) * mps.dt);
  double row_abs_max = 0;  // max_r Σ_k |A_rk| over the unknown rows
  for (std::uint32_t r = 0; r < eq.rows(); ++r) {
    if (!eq.unknown[r]) continue;
    double sum = std::abs(eq.diag[r]);
    for (std::uint32_t k = 0; k < eq.row_len[r]; ++k) sum += std::abs(eq.vals[eq.offsets[r] + k]);
    row_abs_max = std::max(row_abs_max, sum);
  }
  for (std::uint32_t r = 0; r < eq.rows(); ++r) {
    ASSERT_EQ(g.row_len[r], eq.row_len[r]) << "row " << r;
    std::map<std::uint32_t, float> a, b;
    for (std::uint32_t k = 0; k < eq.row_len[r]; ++k) {
      a[eq.cols[eq.offsets[r] + k]] = eq.vals[eq.offsets[r] + k];
      b[g.cols[g.offsets[r] + k]] = g.vals[g.offsets[r] + k];
    }
    ASSERT_EQ(a.size(), b.size()) << "row " << r;
    for (const auto& [c, v] : a) {
      ASSERT_EQ(b.count(c), 1u) << "row " << r << ", column " << c;
      EXPECT_NEAR(b[c], v, 1e-6f * std::abs(v)) << "row " << r << ", column " << c;
    }
    EXPECT_NEAR(g.diag[r], eq.diag[r], 1e-6 * std::abs(eq.diag[r])) << "row " << r;
    EXPECT_NEAR(g.b[r], eq.b[r], 1e-5 * std::abs(eq.b[r]) + b_rounding) << "row " << r;
  }
  const double alpha = 0.5;
  std::vector<float> dc(no.nodes.size(), 0.f), dg(no.nodes.size(), 0.f);
  const double vc = cpu.term(no.out, mean, sd, alpha, &dc), vg = gpu.term(no.out, mean, sd, alpha, &dg);
  EXPECT_NEAR(vg, vc, 1e-5 * vc);
  double gmax = 0;
  for (float d : dc) gmax = std::max(gmax, std::abs(static_cast<double>(d)));
  // dout_k = 2 α sd (A e)_r / ‖b‖² with e = A p̂ − b: b's roundings above move it by up to
  // 2 α sd max_r Σ_k |A_rk| · b_rounding / ‖b‖².
  const double b_norm = eq.rhs_norm();
  const double dout_rounding = 2.0 * alpha * sd * row_abs_max * b_rounding / (b_norm * b_norm);
  for (std::size_t k = 0; k < dc.size(); ++k)
    EXPECT_NEAR(dg[k], dc[k], 1e-4 * gmax + dout_rounding) << "node " << k;
  // Both allowances stay small next to what they bound.
  EXPECT_LT(b_rounding, 1e-3 * b_norm / std::sqrt(static_cast<double>(eq.unknowns())));
  EXPECT_LT(dout_rounding, 0.05 * gmax);
  // A rerun on the GPU gives the same bits (fixed-order sums).
  std::vector<float> again(no.nodes.size(), 0.f);
  EXPECT_EQ(gpu.term(no.out, mean, sd, alpha, &again), vg);
  EXPECT_EQ(again, dg);
}

TrainSettings pressure_settings(int epochs) {
  TrainSettings st;
  st.role = nn::NetRole::pressure;
  st.config = nn::default_config(st.role);
  st.epochs = epochs;
  st.learning_rate = 3e-3;
  st.lr_step_epochs = 100;
  st.holdout = 0.2;
  st.seed = 5;
  return st;
}

double mean_tolerance(Context& ctx, const TrainingData& data, const nn::NetModel& net, double first, double last) {
  const auto errs = evaluate_network(ctx, data, net, data.l0, first, last);
  double s = 0;
  for (const auto& e : errs) s += e.tolerance;
  return errs.empty() ? 0.0 : s / static_cast<double>(errs.size());
}

TEST(TrainingPressureResidual, ZeroWeightIsTheMseLossAndOtherNetsRefuseIt) {
  const TrainingData data = load_training_data({test::small_tank_labels()});
  Context ctx(Backend::cpu);
  TrainSettings st = pressure_settings(2);
  std::vector<EpochReport> plain, zero, weighted;
  const nn::NetModel a = train_network(ctx, data, st, [&](const EpochReport& r) { plain.push_back(r); });
  st.residual_weight = 0.0;
  const nn::NetModel b = train_network(ctx, data, st, [&](const EpochReport& r) { zero.push_back(r); });
  EXPECT_EQ(a.parameters, b.parameters);
  EXPECT_EQ(a.training, b.training);
  ASSERT_EQ(plain.size(), zero.size());
  for (std::size_t e = 0; e < plain.size(); ++e) {
    EXPECT_EQ(plain[e].train_loss, zero[e].train_loss);
    EXPECT_EQ(plain[e].holdout_loss, zero[e].holdout_loss);
    EXPECT_EQ(zero[e].train_residual, 0.0);
  }
  // With a weight the parameters move differently; the reported losses stay the standardised MSE.
  st.residual_weight = 1.0;
  const nn::NetModel c = train_network(ctx, data, st, [&](const EpochReport& r) { weighted.push_back(r); });
  EXPECT_NE(c.parameters, a.parameters);
  EXPECT_NE(c.training.find("pressure equation"), std::string::npos) << c.training;
  EXPECT_NEAR(evaluate_loss(ctx, data, c, data.l0, 0.8, 1.0), weighted.back().holdout_loss,
              1e-6 * (1 + weighted.back().holdout_loss));
  EXPECT_GT(weighted.back().train_residual, 0.0);
  EXPECT_GT(weighted.back().holdout_residual, 0.0);
  // Other nets have no pressure equation; a negative weight is no weight.
  TrainSettings adv = st;
  adv.role = nn::NetRole::advection;
  adv.config = nn::default_config(adv.role);
  EXPECT_THROW(train_network(ctx, data, adv, nullptr), Error);
  st.residual_weight = -1.0;
  EXPECT_THROW(train_network(ctx, data, st, nullptr), Error);
}

TEST(TrainingPressureResidual, LowersTheToleranceOfThePrediction) {
  // The same training (6 epochs of 32 frames), with and without the term: the tolerance
  // ‖A p̂ − b‖/‖b‖ of the prediction on the training and the held-out frames. Observed with α = 10:
  // 0.255 → 0.213 on the training frames (× 0.84) and 0.443 → 0.417 held out (× 0.94); α = 1 and 100
  // give about the same. A net of this reach cannot solve the equation, so the gain is modest.
  const TrainingData data = load_training_data({test::small_tank_labels()});
  Context ctx(Backend::cpu);
  TrainSettings st = pressure_settings(6);
  const nn::NetModel mse = train_network(ctx, data, st, nullptr);
  st.residual_weight = 10.0;
  const nn::NetModel phys = train_network(ctx, data, st, nullptr);
  const double train_mse = mean_tolerance(ctx, data, mse, 0.0, 0.8), train_phys = mean_tolerance(ctx, data, phys, 0.0, 0.8);
  const double held_mse = mean_tolerance(ctx, data, mse, 0.8, 1.0), held_phys = mean_tolerance(ctx, data, phys, 0.8, 1.0);
  std::printf("tolerance, training frames: MSE %.4f, MSE + residual %.4f; held out: %.4f, %.4f\n", train_mse,
              train_phys, held_mse, held_phys);
  EXPECT_LT(train_phys, 0.93 * train_mse);
  EXPECT_LT(held_phys, 1.02 * held_mse);
}

TEST(TrainingPressureResidualCuda, TrainsAsOnTheCpu) {
  // Two epochs with the term on both backends: the same losses and residuals up to the float
  // rounding the runs accumulate (the GPU's reductions add in another order).
  FGN_REQUIRE_CUDA();
  const TrainingData data = load_training_data({test::small_tank_labels()});
  TrainSettings st = pressure_settings(2);
  st.residual_weight = 1.0;
  Context cpu(Backend::cpu), gpu(Backend::cuda);
  std::vector<EpochReport> rc, rg;
  train_network(cpu, data, st, [&](const EpochReport& r) { rc.push_back(r); });
  train_network(gpu, data, st, [&](const EpochReport& r) { rg.push_back(r); });
  ASSERT_EQ(rc.size(), rg.size());
  for (std::size_t e = 0; e < rc.size(); ++e) {
    EXPECT_NEAR(rg[e].train_loss, rc[e].train_loss, 0.02 * rc[e].train_loss) << "epoch " << e;
    EXPECT_NEAR(rg[e].holdout_loss, rc[e].holdout_loss, 0.02 * rc[e].holdout_loss) << "epoch " << e;
    EXPECT_NEAR(rg[e].train_residual, rc[e].train_residual, 0.02 * rc[e].train_residual) << "epoch " << e;
    EXPECT_NEAR(rg[e].holdout_residual, rc[e].holdout_residual, 0.02 * rc[e].holdout_residual) << "epoch " << e;
  }
}

}  // namespace
}  // namespace fgn
