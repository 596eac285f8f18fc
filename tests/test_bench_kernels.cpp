// The "kernels" benchmark suite (bench/harness/suite_kernels.cpp) in quick mode: machine limits and
// every kernel row with a positive time and a plausible share of its limit, on the CPU and the GPU.
#include <gtest/gtest.h>

#include <string>

#include "harness/harness.hpp"
#include "test_util.hpp"

namespace fgn::bench {
namespace {

void check_quick_suite(Backend backend) {
  Options o;
  o.backend = backend;
  o.quick = true;
  o.verbose = false;
  const SuiteResult r = run_kernels(o);
  EXPECT_EQ(r.name, "kernels");
  ASSERT_EQ(r.tables.size(), 2u);

  // Limits: positive, each with how it was obtained.
  const auto& limits = r.data.at("limits");
  EXPECT_GT(limits.at("bandwidth_gbs").get<double>(), 0.0);
  EXPECT_GT(limits.at("peak_gflops").get<double>(), 0.0);
  ASSERT_EQ(r.tables[0].rows.size(), 2u);
  for (const auto& row : r.tables[0].rows) {
    ASSERT_EQ(row.size(), 3u);
    EXPECT_FALSE(row[2].empty());
  }

  // Kernel rows: the table and the JSON agree; times positive, shares in (0, 150] % (a kernel can
  // slightly beat a measured limit).
  const auto& rows = r.data.at("rows");
  ASSERT_GE(rows.size(), 4u);  // neighbour search, two MLPs, message passing, CG at least
  ASSERT_EQ(r.tables[1].rows.size(), rows.size());
  bool neighbour = false, mlp = false, message = false, cg = false;
  for (const auto& row : rows) {
    const std::string kernel = row.at("kernel").get<std::string>();
    SCOPED_TRACE(kernel);
    EXPECT_GT(row.at("ms").get<double>(), 0.0);
    EXPECT_GT(row.at("amount").get<double>(), 0.0);
    EXPECT_GT(row.at("limit").get<double>(), 0.0);
    const double pct = row.at("percent").get<double>();
    EXPECT_GT(pct, 0.0);
    EXPECT_LE(pct, 150.0);
    neighbour |= kernel.find("neighbour search") != std::string::npos;
    mlp |= kernel.find("MLP") != std::string::npos;
    message |= kernel.find("message passing") != std::string::npos;
    cg |= kernel.find("CG") != std::string::npos;
  }
  EXPECT_TRUE(neighbour);
  EXPECT_TRUE(mlp);
  EXPECT_TRUE(message);
  EXPECT_TRUE(cg);
  for (const auto& row : r.tables[1].rows) {
    ASSERT_EQ(row.size(), r.tables[1].header.size());
    EXPECT_NE(row.back().find('%'), std::string::npos);
  }
  EXPECT_FALSE(r.tables[1].markdown().empty());
}

TEST(BenchKernels, QuickSuiteOnTheCpu) { check_quick_suite(Backend::cpu); }

TEST(BenchKernelsCuda, QuickSuiteOnTheGpu) {
  FGN_REQUIRE_CUDA();
  check_quick_suite(Backend::cuda);
}

}  // namespace
}  // namespace fgn::bench
