// Memory estimates: the allocation ledger counts what buffers hold, the estimate of each solver on
// each backend is within its stated range of the peak actually held on scenes the coefficients were
// not fitted to (CPU here; on the GPU the device peak, CUDA cases), and a run that does not fit is
// refused with the numbers.
#include <gtest/gtest.h>

#include <string>

#include "fgn/buffer.hpp"
#include "fgn/context.hpp"
#include "fgn/detail/runtime.hpp"
#include "fgn/fgn_solver.hpp"
#include "fgn/memory_estimate.hpp"
#include "fgn/mps.hpp"
#include "fgn/nn/model.hpp"
#include "fgn/scene.hpp"
#include "test_util.hpp"

namespace fgn {
namespace {

TEST(MemoryEstimate, LedgerCountsBuffers) {
  const auto before = detail::allocation_stats(MemorySpace::host);
  detail::reset_allocation_peak(MemorySpace::host);
  {
    Buffer<float> a(1000, MemorySpace::host);
    Buffer<double> b(500, MemorySpace::host);
    const std::size_t held = a.capacity() * sizeof(float) + b.capacity() * sizeof(double);
    EXPECT_GE(held, 8000u);
    EXPECT_EQ(detail::allocation_stats(MemorySpace::host).current, before.current + held);
    EXPECT_EQ(detail::allocation_stats(MemorySpace::host).peak, before.current + held);
  }
  EXPECT_EQ(detail::allocation_stats(MemorySpace::host).current, before.current);
}

// Peak bytes held in `space` while a solver of `kind` is built and takes three steps.
std::size_t solver_peak(Backend backend, SolverKind kind, const Scene& s, const HostParticles& p, const nn::FgnModel& m) {
  Context ctx(backend);
  const detail::AllocationPeak held(ctx.space());
  if (kind == SolverKind::mps) {
    MpsSolver solver(ctx, s, p);
    for (int k = 0; k < 3; ++k) solver.step();
  } else {
    FgnSolver solver(ctx, s, p, m, "shipped model");
    for (int k = 0; k < 3; ++k) solver.step();
  }
  ctx.synchronize();
  return held.bytes();
}

void expect_estimate_bounds_peak(Backend backend) {
  const nn::FgnModel model = nn::load_model(test::source_path("models/fgn_default.h5"));
  // Scenes other than the 4k and 30k dam collapses the coefficients were fitted to.
  for (const char* file : {"scenes/water_fall_25k.json", "scenes/bunny_obstacle.json", "scenes/test/case0.json"}) {
    const Scene s = load_scene(test::source_path(file));
    const HostParticles p = build_particles(s);
    for (SolverKind kind : {SolverKind::mps, SolverKind::fgn}) {
      const double peak = static_cast<double>(solver_peak(backend, kind, s, p, model));
      const double estimate = static_cast<double>(estimate_memory(kind, p.counts(), backend).bytes);
      SCOPED_TRACE(std::string(file) + (kind == SolverKind::mps ? " MPS" : " FGN"));
      // The refusal adds 25 %: the estimate with it must cover the peak, and the estimate alone must
      // not be far above it (a useless refusal).
      EXPECT_GE(1.25 * estimate, peak);
      EXPECT_LE(estimate, 1.5 * peak);
    }
  }
}

TEST(MemoryEstimate, BoundsTheSolversPeakOnOtherScenes) { expect_estimate_bounds_peak(Backend::cpu); }

TEST(MemoryEstimateCuda, BoundsTheSolversDevicePeakOnOtherScenes) {
  FGN_REQUIRE_CUDA();
  expect_estimate_bounds_peak(Backend::cuda);
}

TEST(MemoryEstimate, RefusesARunThatDoesNotFitWithTheNumbers) {
  ParticleCounts c;
  c.fluid = 1000000;
  c.wall = 300000;
  c.dummy = 300000;
  const MemoryEstimate e = estimate_memory(SolverKind::mps, c, Backend::cuda);
  EXPECT_GT(e.bytes, 3ull << 30);  // about 3 GiB for a million fluid particles
  const std::size_t gib = std::size_t{1} << 30;
  EXPECT_NO_THROW(require_memory(e, 8 * gib, 16 * gib, "big.json"));
  try {
    require_memory(e, 2 * gib, 16 * gib, "big.json");
    ADD_FAILURE() << "a run needing more than the free memory was not refused";
  } catch (const OutOfDeviceMemory& x) {
    const std::string m = x.what();
    EXPECT_NE(m.find("big.json: too large for the GPU"), std::string::npos) << m;
    EXPECT_NE(m.find("1600000 particles"), std::string::npos) << m;
    EXPECT_NE(m.find("2.00 GiB free of 16.00 GiB"), std::string::npos) << m;
  }
  // The CPU backend has no device memory to check.
  Context cpu(Backend::cpu);
  EXPECT_NO_THROW(require_device_memory(cpu, SolverKind::fgn, Scene{}, c, 0));
}

}  // namespace
}  // namespace fgn
