// The accuracy suite of the benchmark harness: the Pareto front against a brute-force dominance
// check, and the quick suite's structure on the CPU (a row per candidate, a candidate with the
// reference's own settings scoring zero error, a non-dominated front, the plot).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "fgn/error.hpp"
#include "harness/harness.hpp"

namespace fgn::bench {
namespace {

// The front by definition: finite points that no other finite point dominates, ordered by cost,
// then error, then index.
std::vector<std::size_t> brute_front(const std::vector<double>& c, const std::vector<double>& e) {
  std::vector<std::size_t> front;
  for (std::size_t i = 0; i < c.size(); ++i) {
    if (!std::isfinite(c[i]) || !std::isfinite(e[i])) continue;
    bool dominated = false;
    for (std::size_t j = 0; j < c.size() && !dominated; ++j) {
      if (j == i || !std::isfinite(c[j]) || !std::isfinite(e[j])) continue;
      dominated = c[j] <= c[i] && e[j] <= e[i] && (c[j] < c[i] || e[j] < e[i]);
    }
    if (!dominated) front.push_back(i);
  }
  std::sort(front.begin(), front.end(), [&](std::size_t a, std::size_t b) {
    if (c[a] != c[b]) return c[a] < c[b];
    if (e[a] != e[b]) return e[a] < e[b];
    return a < b;
  });
  return front;
}

TEST(BenchAccuracy, ParetoFrontMatchesBruteForce) {
  const double inf = std::numeric_limits<double>::infinity(), nan = std::numeric_limits<double>::quiet_NaN();
  std::mt19937 rng(7);
  for (int trial = 0; trial < 2000; ++trial) {
    const std::size_t n = rng() % 25;
    // Few distinct values in some trials (many ties in cost, error or both), continuous in others.
    const int levels = trial % 3 == 0 ? 4 : trial % 3 == 1 ? 12 : 0;
    std::uniform_real_distribution<double> u(0.0, 1.0);
    auto value = [&] {
      const double r = u(rng);
      if (r < 0.05) return nan;
      if (r < 0.08) return inf;
      if (r < 0.10) return -inf;
      return levels > 0 ? static_cast<double>(rng() % levels) : u(rng) * 10 - 2;
    };
    std::vector<double> c(n), e(n);
    for (std::size_t i = 0; i < n; ++i) {
      c[i] = value();
      e[i] = value();
    }
    EXPECT_EQ(pareto_front(c, e), brute_front(c, e)) << "trial " << trial << ", " << n << " points";
  }
}

TEST(BenchAccuracy, ParetoFrontEdgeCases) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  EXPECT_TRUE(pareto_front({}, {}).empty());
  EXPECT_EQ(pareto_front({2.0}, {3.0}), (std::vector<std::size_t>{0}));
  EXPECT_TRUE(pareto_front({nan}, {1.0}).empty());
  // Equal points do not dominate each other; a trade-off keeps both ends; cheaper and better wins.
  EXPECT_EQ(pareto_front({1, 1}, {5, 5}), (std::vector<std::size_t>{0, 1}));
  EXPECT_EQ(pareto_front({3, 1, 2}, {1, 3, 2}), (std::vector<std::size_t>{1, 2, 0}));
  EXPECT_EQ(pareto_front({1, 2, 3}, {1, 2, 3}), (std::vector<std::size_t>{0}));
  // Same cost, larger error: dominated; same error, larger cost: dominated.
  EXPECT_EQ(pareto_front({1, 1, 2}, {2, 3, 2}), (std::vector<std::size_t>{0}));
  // A non-finite point never dominates.
  EXPECT_EQ(pareto_front({nan, 5}, {0, 5}), (std::vector<std::size_t>{1}));
  EXPECT_THROW(pareto_front({1, 2}, {1}), Error);
}

TEST(BenchAccuracy, QuickSuiteOnCpu) {
  const std::filesystem::path dir =
      std::filesystem::temp_directory_path() / ("fgn_bench_accuracy_" + std::to_string(std::random_device{}()));
  std::filesystem::create_directories(dir);
  Options o;
  o.quick = true;
  o.backend = Backend::cpu;
  o.out_dir = dir.string();
  o.verbose = false;
  // The quick candidates plus one with the reference's own settings (scene dt / 4 = 0.5 ms, CG rtol
  // 1e-8 ≤ 1000 iterations): it must reproduce the reference.
  std::vector<AccuracyCandidate> cands = accuracy_candidates(true);
  ASSERT_GE(cands.size(), 3u);
  AccuracyCandidate same;
  same.dt = 0.0005f;
  same.cg_tolerance = 1e-8;
  same.cg_relative = true;
  same.cg_max_iterations = 1000;
  cands.push_back(same);
  const std::size_t same_row = cands.size() - 1;
  // FGN at ten times the shipped model's dt (2 ms): that model blows up within a few steps, which
  // exercises the unstable row (either outcome is checked for consistency).
  AccuracyCandidate coarse;
  coarse.solver = SolverSettings::Type::fgn;
  coarse.dt = 0.02f;
  cands.push_back(coarse);
  const std::size_t coarse_row = cands.size() - 1;

  const SuiteResult r = run_accuracy(o, cands);
  EXPECT_EQ(r.name, "accuracy");
  ASSERT_EQ(r.tables.size(), 2u);
  const Table& t = r.tables[0];
  ASSERT_EQ(t.rows.size(), cands.size());
  for (const auto& row : t.rows) EXPECT_EQ(row.size(), t.header.size());
  EXPECT_FALSE(t.markdown().empty());

  const auto& times = r.data.at("comparison_times_s");
  ASSERT_EQ(times.size(), 3u);  // 0.02, 0.04, 0.06 s
  EXPECT_NEAR(times.back().get<double>(), 0.06, 1e-9);
  const auto& rows = r.data.at("rows");
  ASSERT_EQ(rows.size(), cands.size());
  const bool have_model = std::filesystem::exists(std::string(FGN_SOURCE_DIR) + "/models/fgn_default.h5");
  std::vector<double> cost, error;
  for (std::size_t i = 0; i < rows.size(); ++i) {
    const auto& row = rows[i];
    const bool fgn = row.at("solver") == "fgn";
    EXPECT_EQ(row.at("solver"), cands[i].solver == SolverSettings::Type::fgn ? "fgn" : "mps");
    EXPECT_NEAR(row.at("dt_s").get<double>(), cands[i].dt, 1e-9);
    if (fgn && !have_model) {
      EXPECT_EQ(row.at("status"), "not_run");
      EXPECT_EQ(t.rows[i].back().rfind("not run", 0), 0u) << t.rows[i].back();
    } else if (i == coarse_row && row.at("status") == "unstable") {
      const double at = row.at("unstable_at_s").get<double>();
      EXPECT_GT(at, 0.0);
      EXPECT_LE(at, 0.06 + 1e-9);
      EXPECT_FALSE(row.at("on_front").get<bool>());
      EXPECT_EQ(t.rows[i].back().rfind("unstable at t = ", 0), 0u) << t.rows[i].back();
    } else {
      // 0.06 s of a dam collapse is stable for every other setting; FGN runs when a trained model exists.
      EXPECT_EQ(row.at("status"), "ok") << row.at("label") << ": " << row.at("message");
    }
    if (row.at("status") != "ok") {
      cost.push_back(std::numeric_limits<double>::quiet_NaN());
      error.push_back(std::numeric_limits<double>::quiet_NaN());
      continue;
    }
    EXPECT_EQ(row.at("per_time").size(), times.size());
    EXPECT_EQ(row.at("steps").get<std::int64_t>(), std::llround(0.06 / cands[i].dt));
    EXPECT_GT(row.at("s_per_simulated_s").get<double>(), 0.0);
    EXPECT_GE(row.at("chamfer_mean_mm").get<double>(), 0.0);
    EXPECT_GT(row.at("density_deviation_mean").get<double>(), 0.0);
    EXPECT_GT(row.at("divergence_mean").get<double>(), 0.0);
    cost.push_back(row.at("s_per_simulated_s").get<double>());
    error.push_back(row.at("chamfer_mean_mm").get<double>());
  }

  // The reference's own settings reproduce it: (almost) no distance, the same field metrics.
  const auto& same_json = rows[same_row];
  EXPECT_LT(same_json.at("chamfer_mean_mm").get<double>(), 1e-3);
  EXPECT_NEAR(same_json.at("density_deviation_ratio").get<double>(), 1.0, 1e-3);
  EXPECT_NEAR(same_json.at("divergence_ratio").get<double>(), 1.0, 1e-3);
  // Every other setting differs from the reference (time step, solver), so its fluid is elsewhere.
  for (std::size_t i = 0; i < cands.size(); ++i) {
    if (i == same_row) continue;
    if (rows[i].at("status") == "ok") {
      EXPECT_GT(rows[i].at("chamfer_mean_mm").get<double>(), 1e-3) << rows[i].at("label");
    }
  }

  // The front: non-empty, exactly the non-dominated rows, each marked, listed in the second table.
  const std::vector<std::size_t> front = r.data.at("front").get<std::vector<std::size_t>>();
  ASSERT_FALSE(front.empty());
  EXPECT_EQ(front, brute_front(cost, error));
  for (std::size_t i = 0; i < rows.size(); ++i)
    EXPECT_EQ(rows[i].at("on_front").get<bool>(), std::find(front.begin(), front.end(), i) != front.end());
  EXPECT_EQ(r.tables[1].rows.size(), front.size());

  ASSERT_EQ(r.plots.size(), 1u);
  EXPECT_EQ(r.plots[0], "accuracy_pareto.png");
  const std::filesystem::path png = dir / r.plots[0];
  ASSERT_TRUE(std::filesystem::exists(png));
  std::ifstream f(png, std::ios::binary);
  char sig[8] = {};
  f.read(sig, 8);
  EXPECT_EQ(std::string(sig + 1, 3), "PNG");
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace fgn::bench
