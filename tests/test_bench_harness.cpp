// The benchmark harness (bench/harness): its scenes, timing and formatting, and the breakdown and
// scaling suites in quick mode on each backend.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <string>

#include "fgn/fgn_solver.hpp"
#include "fgn/mps.hpp"
#include "fgn/scene.hpp"
#include "harness/harness.hpp"
#include "test_util.hpp"

namespace fgn {
namespace {

TEST(BenchHarness, DamCollapseSceneMatchesTheShippedThirtyThousand) {
  const Scene shipped = load_scene(test::source_path("scenes/dam_collapse_30k.json"));
  const Scene built = bench::dam_collapse_scene(30000, 0);
  const HostParticles a = build_particles(shipped), b = build_particles(built);
  EXPECT_EQ(b.counts().fluid, 30000u);
  EXPECT_EQ(a.counts().fluid, b.counts().fluid);
  EXPECT_EQ(a.counts().wall, b.counts().wall);
  EXPECT_EQ(a.counts().dummy, b.counts().dummy);
}

TEST(BenchHarness, PlacementsMoveTheColumnInsideTheTank) {
  const Scene base = bench::dam_collapse_scene(4000, 0);
  bool moved = false;
  for (std::uint64_t seed = 1; seed <= 5; ++seed) {
    const Scene s = bench::dam_collapse_scene(4000, seed);
    ASSERT_EQ(s.fluid.size(), 1u);
    const Aabb& box = s.fluid[0].box;
    EXPECT_GE(box.min.x, s.container.interior.min.x - 1e-6f);
    EXPECT_LE(box.max.x, s.container.interior.max.x + 1e-6f);
    EXPECT_EQ(build_particles(s).counts().fluid, build_particles(base).counts().fluid);
    moved = moved || box.min.x != base.fluid[0].box.min.x;
  }
  EXPECT_TRUE(moved);
  EXPECT_THROW(bench::dam_collapse_scene(3, 0), Error);
}

TEST(BenchHarness, FormatsCells) {
  EXPECT_EQ(bench::fmt(0.1234), "0.123");
  EXPECT_EQ(bench::fmt(12.345), "12.3");
  EXPECT_EQ(bench::fmt(1234.6), "1235");
  EXPECT_EQ(bench::fmt(2.5e-5), "2.50e-05");
  EXPECT_EQ(bench::fmt(0), "0");
  EXPECT_EQ(bench::fmt_count(30000), "30,000");
  EXPECT_EQ(bench::fmt_count(999), "999");
  EXPECT_EQ(bench::fmt_count(1557456), "1,557,456");
  bench::Table t;
  t.title = "T";
  t.header = {"a", "b"};
  t.rows = {{"1", "2"}, {"3"}};
  EXPECT_EQ(t.markdown(), "### T\n\n| a | b |\n|---|---|\n| 1 | 2 |\n| 3 |  |\n");
}

TEST(BenchHarness, TimeStepsRunsWarmupThenTimedSteps) {
  Context ctx(Backend::cpu);
  int calls = 0;
  const bench::StepTiming t = bench::time_steps(ctx, 3, 7, [&] { ++calls; });
  EXPECT_EQ(calls, 10);
  EXPECT_EQ(t.steps, 7);
  EXPECT_LE(t.min_ms, t.median_ms);
  EXPECT_LE(t.median_ms, t.max_ms);
  EXPECT_GE(t.mean_ms, t.min_ms);
  EXPECT_THROW(bench::time_steps(ctx, 0, 0, [] {}), Error);
}

void check_breakdown(Backend backend) {
  bench::Options o;
  o.backend = backend;
  o.quick = true;
  o.verbose = false;
  const bench::SuiteResult r = bench::run_breakdown(o);
  EXPECT_EQ(r.name, "breakdown");
  ASSERT_EQ(r.tables.size(), 3u);  // summary, FGN stages, MPS stages
  const std::size_t fgn_rows = backend == Backend::cuda ? 2 : 1;
  ASSERT_EQ(r.data["rows"].size(), fgn_rows + 2);
  for (const auto& row : r.data["rows"]) {
    EXPECT_GT(row["median_ms"].get<double>(), 0.0);
    double sum = 0;
    for (const auto& [name, ms] : row["stages_ms"].items()) {
      EXPECT_GE(ms.get<double>(), 0.0) << name;
      sum += ms.get<double>();
    }
    EXPECT_GT(sum, 0.0);
  }
  // The MPS rows report their CG iterations; the capped setting takes at most 10.
  EXPECT_GT(r.data["rows"][fgn_rows]["cg_iterations"].get<double>(), 0.0);
  EXPECT_LE(r.data["rows"][fgn_rows + 1]["cg_iterations"].get<double>(), 10.0);
  EXPECT_EQ(r.tables[1].rows.size(), static_cast<std::size_t>(fgn_stage_count) + 1);
  EXPECT_EQ(r.tables[2].rows.size(), static_cast<std::size_t>(mps_stage_count) + 1);
}

TEST(BenchHarness, BreakdownQuickOnCpu) { check_breakdown(Backend::cpu); }

TEST(BenchHarnessCuda, BreakdownQuick) {
  FGN_REQUIRE_CUDA();
  check_breakdown(Backend::cuda);
}

void check_scaling(Backend backend) {
  const std::filesystem::path dir =
      std::filesystem::temp_directory_path() / ("fgn_bench_scaling_" + std::string(to_string(backend)));
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  bench::Options o;
  o.backend = backend;
  o.quick = true;
  o.verbose = false;
  o.out_dir = dir.string();
  const bench::SuiteResult r = bench::run_scaling(o);
  ASSERT_EQ(r.data["rows"].size(), 2u);
  std::size_t previous = 0;
  for (const auto& row : r.data["rows"]) {
    EXPECT_GT(row["fluid"].get<std::size_t>(), previous);
    previous = row["fluid"].get<std::size_t>();
    EXPECT_EQ(row["placements"].get<int>(), 2);
    for (const char* col : {"FGN", "MPS rtol 1e-5", "MPS atol 0.1, 10 it"}) {
      ASSERT_TRUE(row.contains(col)) << col;
      EXPECT_GT(row[col]["median_ms"].get<double>(), 0.0) << col;
      EXPECT_LE(row[col]["min_ms"].get<double>(), row[col]["median_ms"].get<double>()) << col;
      EXPECT_LE(row[col]["median_ms"].get<double>(), row[col]["max_ms"].get<double>()) << col;
    }
    EXPECT_EQ(row.contains("FGN fused"), backend == Backend::cuda);
  }
  ASSERT_EQ(r.plots.size(), 1u);
  EXPECT_TRUE(std::filesystem::exists(dir / r.plots[0]));
  std::filesystem::remove_all(dir);
}

TEST(BenchHarness, ScalingQuickOnCpu) { check_scaling(Backend::cpu); }

TEST(BenchHarnessCuda, ScalingQuick) {
  FGN_REQUIRE_CUDA();
  check_scaling(Backend::cuda);
}

void check_features(Backend backend) {
  bench::Options o;
  o.backend = backend;
  o.quick = true;
  o.verbose = false;
  const bench::SuiteResult r = bench::run_features(o);
  EXPECT_EQ(r.name, "features");
  ASSERT_EQ(r.data["rows"].size(), 4u);  // plain, obstacle, emitter and sink, moving container
  const auto& rows = r.data["rows"];
  EXPECT_GT(rows[1]["boundary"].get<std::size_t>(), rows[0]["boundary"].get<std::size_t>());  // the obstacle
  EXPECT_EQ(rows[2]["boundary"], rows[0]["boundary"]);
  EXPECT_EQ(rows[3]["boundary"], rows[0]["boundary"]);
  for (const auto& row : rows)
    for (const char* solver : {"mps", "fgn"}) {
      EXPECT_GT(row[solver]["median_ms"].get<double>(), 0.0) << row["scene"] << " " << solver;
      EXPECT_GE(row[solver]["stages_ms"]["bookkeeping"].get<double>(), 0.0);
    }
  ASSERT_EQ(r.tables.size(), 1u);
  EXPECT_EQ(r.tables[0].rows.size(), 4u);
}

TEST(BenchHarness, FeaturesQuickOnCpu) { check_features(Backend::cpu); }

TEST(BenchHarnessCuda, FeaturesQuick) {
  FGN_REQUIRE_CUDA();
  check_features(Backend::cuda);
}

}  // namespace
}  // namespace fgn
