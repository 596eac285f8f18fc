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
    solver.set_fused_inference(kind == SolverKind::fgn_fused);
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
    for (SolverKind kind : {SolverKind::mps, SolverKind::fgn, SolverKind::fgn_fused}) {
      if (kind == SolverKind::fgn_fused && backend != Backend::cuda) continue;  // the CPU has no fused kernels
      const double peak = static_cast<double>(solver_peak(backend, kind, s, p, model));
      const double estimate = static_cast<double>(estimate_memory(kind, p.counts(), backend).bytes);
      SCOPED_TRACE(std::string(file) + " " + to_string(kind));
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

// On the GPU the fused inference holds less than the layer-by-layer one; on the CPU the FGN solver
// streams its node networks either way and never needs the fused kernels for memory.
TEST(MemoryEstimate, FusedInferenceEstimateIsTheSmallerOnTheGpu) {
  for (const char* file : {"scenes/dam_collapse_4k.json", "scenes/dam_collapse_30k.json", "scenes/water_fall_25k.json"}) {
    SCOPED_TRACE(file);
    const Scene s = load_scene(test::source_path(file));
    const ParticleCounts c = build_particles(s).counts();
    const std::size_t layers = estimate_memory(SolverKind::fgn, c, Backend::cuda).bytes;
    const std::size_t fused = estimate_memory(SolverKind::fgn_fused, c, Backend::cuda).bytes;
    EXPECT_LT(fused, layers);
    EXPECT_GT(fused, layers / 3);
    EXPECT_EQ(estimate_memory(SolverKind::fgn_fused, c, Backend::cpu).bytes,
              estimate_memory(SolverKind::fgn, c, Backend::cpu).bytes);
    Context cpu(Backend::cpu);
    EXPECT_FALSE(fgn_needs_fused_inference(cpu, s, c, 0, true));
  }
  ParticleCounts big;
  big.fluid = 1000000;
  big.wall = 600000;
  try {
    require_memory(estimate_memory(SolverKind::fgn_fused, big, Backend::cuda), std::size_t{1} << 30,
                   std::size_t{16} << 30, "big.json");
    ADD_FAILURE() << "a run needing more than the free memory was not refused";
  } catch (const OutOfDeviceMemory& x) {
    const std::string m = x.what();
    EXPECT_NE(m.find("the FGN (fused inference) solver needs about"), std::string::npos) << m;
  }
}

// Device memory left between the fused and the layer-by-layer estimates (the rest held by a filler
// allocation): the FGN solver starts with the fused inference, steps, and refuses to turn it off;
// with less than the fused estimate free, it is refused with that estimate.
TEST(MemoryEstimateCuda, FgnRunsTheFusedInferenceWhenOnlyItFits) {
  FGN_REQUIRE_CUDA();
  const nn::FgnModel model = nn::load_model(test::source_path("models/fgn_default.h5"));
  const Scene s = load_scene(test::source_path("scenes/dam_collapse_30k.json"));
  const HostParticles p = build_particles(s);
  const double layers = 1.25 * static_cast<double>(estimate_memory(SolverKind::fgn, p.counts(), Backend::cuda).bytes);
  const double fused = 1.25 * static_cast<double>(estimate_memory(SolverKind::fgn_fused, p.counts(), Backend::cuda).bytes);
  Context ctx(Backend::cuda);
  struct Filler {
    void* p = nullptr;
    ~Filler() { detail::cuda::device_free(p); }
  };
  const auto fill_to = [](double leave) {  // holds all free memory but `leave` bytes
    std::size_t free_bytes = 0, total_bytes = 0;
    detail::cuda::memory_info(free_bytes, total_bytes);
    const auto keep = static_cast<std::size_t>(leave);
    EXPECT_GT(free_bytes, keep);
    return detail::cuda::device_allocate(free_bytes - keep);
  };
  {
    const Filler filler{fill_to(0.5 * (fused + layers))};
    FgnSolver solver(ctx, s, p, model, "shipped model");
    EXPECT_TRUE(solver.fused_for_memory());
    EXPECT_TRUE(solver.fused_inference());
    EXPECT_THROW(solver.set_fused_inference(false), OutOfDeviceMemory);
    EXPECT_TRUE(solver.fused_inference());
    for (int k = 0; k < 3; ++k) solver.step();
    EXPECT_EQ(solver.last_stats().fluid, p.counts().fluid);
  }
  {
    const Filler filler{fill_to(0.8 * fused)};
    try {
      FgnSolver solver(ctx, s, p, model, "shipped model");
      ADD_FAILURE() << "a run that fits in neither inference was not refused";
    } catch (const OutOfDeviceMemory& x) {
      const std::string m = x.what();
      EXPECT_NE(m.find("the FGN (fused inference) solver needs about"), std::string::npos) << m;
    }
  }
  FgnSolver solver(ctx, s, p, model, "shipped model");  // the memory back: layer by layer again
  EXPECT_FALSE(solver.fused_for_memory());
  EXPECT_FALSE(solver.fused_inference());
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
