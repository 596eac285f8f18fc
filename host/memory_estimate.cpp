// Memory estimates of the solvers (include/fgn/memory_estimate.hpp).
#include "fgn/memory_estimate.hpp"

#include <cstdio>

#include "fgn/detail/runtime.hpp"

namespace fgn {
namespace {

// Coefficients fitted to the peak bytes held (detail::allocation_stats) over three steps of the
// 4k and 30k dam collapses (32,224 particles, 4,000 fluid; 87,856, 30,000) with the shipped model:
//   MPS 33.2 MiB and 127.9 MiB, the same buffers on both backends (CPU backend). The fit also
//   matches the GPU's measured use on an H100 (bench/RESULTS.md): 30k 130 MiB (fit 132), 200k
//   724 MiB (fit 700), 1M 3224 MiB (fit 3183).
//   FGN on the CPU 25.8 MiB and 119.9 MiB (the node networks streamed, nn::Network::infer).
//   FGN on the GPU 60.4 MiB and 290.0 MiB: the layer-by-layer inference (nn::Network::forward with
//   its cache, every layer's activations held), measured on the CPU backend running that path. On
//   an H100 the device peaks of the water fall, the bunny and test scene 0 are 311, 70.8 and 96.4 MB
//   (fit 287, 82.4 and 95.4 MB; 2026-12-21). Building the inference graphs without their transposes
//   and graph 2 from the number density's list took 7–9 % off the FGN device memory since (H200,
//   the drop in free memory over a run: 30k 366 → 340 MiB, 1M 9094 → 8268 MiB), and folding the
//   residual add into the dense layers more; the coefficients are kept: the ledger's peaks on an
//   H200 since (2026-12-22, fgn_bench_fgn) are 30k 297 MiB (fit 290), 1M 7520 MiB (fit 8209).
//   FGN on the GPU with the fused inference: the per-particle coefficient of the layer-by-layer
//   inference (the lists, grids and particle arrays, which both hold) and a per-fluid one fitted to
//   the ledger's peak of the same 30k run, 175 MiB; the 1M run's peak, 4150 MiB, is 5 % below
//   that fit (4376 MiB).
struct Coefficients {
  double per_particle, per_fluid;  // bytes
};
constexpr Coefficients mps_bytes{825, 2053}, fgn_cpu_bytes{502, 2722}, fgn_gpu_bytes{1114, 6873},
    fgn_fused_gpu_bytes{1114, 2853};
constexpr double margin = 1.25;  // splashes and compression change the neighbour counts

std::string gib(double bytes) {
  char b[32];
  std::snprintf(b, sizeof b, "%.2f GiB", bytes / (1024.0 * 1024.0 * 1024.0));
  return b;
}

// The estimate with its margin, against the free memory.
bool fits(const MemoryEstimate& e, std::size_t free_bytes) {
  return margin * static_cast<double>(e.bytes) <= static_cast<double>(free_bytes);
}

// A run of `scene` on the GPU from `counts` after `start_step` steps: the fluid its emitters let in up
// to the scene's run.steps, what a refusal names, and the device's free memory now.
struct DeviceRun {
  ParticleCounts at_end;
  std::string what;
  std::size_t free_bytes = 0, total_bytes = 0;
};
DeviceRun device_run(const Scene& scene, const ParticleCounts& counts, std::int64_t start_step) {
  DeviceRun r;
  r.at_end = counts;
  r.at_end.fluid += emitted_in_steps(scene, scene.run.steps) - emitted_in_steps(scene, start_step);
  r.what = scene.origin();
  if (r.at_end.fluid > counts.fluid)
    r.what += detail::concat(" (with the fluid its emitters let in by step ", scene.run.steps, ")");
  detail::cuda::memory_info(r.free_bytes, r.total_bytes);
  return r;
}

}  // namespace

const char* to_string(SolverKind solver) {
  switch (solver) {
    case SolverKind::mps: return "MPS";
    case SolverKind::fgn: return "FGN";
    case SolverKind::fgn_fused: return "FGN (fused inference)";
  }
  return "?";
}

MemoryEstimate estimate_memory(SolverKind solver, const ParticleCounts& counts, Backend backend) {
  MemoryEstimate e;
  e.solver = solver;
  e.particles = counts.total();
  e.fluid = counts.fluid;
  const Coefficients& k = solver == SolverKind::mps    ? mps_bytes
                          : backend != Backend::cuda   ? fgn_cpu_bytes
                          : solver == SolverKind::fgn ? fgn_gpu_bytes
                                                       : fgn_fused_gpu_bytes;
  e.bytes = static_cast<std::size_t>(k.per_particle * static_cast<double>(e.particles) +
                                     k.per_fluid * static_cast<double>(e.fluid));
  return e;
}

void require_memory(const MemoryEstimate& e, std::size_t free_bytes, std::size_t total_bytes, const std::string& what) {
  if (fits(e, free_bytes)) return;
  const double need = margin * static_cast<double>(e.bytes);
  throw OutOfDeviceMemory(detail::concat(
      what, ": too large for the GPU: the ", to_string(e.solver), " solver needs about ",
      gib(need), " for ", e.particles, " particles (", e.fluid, " fluid; estimate with a 25 % margin), and the GPU has ",
      gib(static_cast<double>(free_bytes)), " free of ", gib(static_cast<double>(total_bytes)),
      "; use a coarser or smaller scene, or the CPU backend (--backend cpu)"));
}

bool fgn_needs_fused_inference(const Context& ctx, const Scene& scene, const ParticleCounts& counts,
                               std::int64_t start_step, bool can_fuse) {
  if (ctx.backend() != Backend::cuda) return false;
  const DeviceRun r = device_run(scene, counts, start_step);
  const MemoryEstimate layers = estimate_memory(SolverKind::fgn, r.at_end, Backend::cuda);
  if (fits(layers, r.free_bytes)) return false;
  require_memory(can_fuse ? estimate_memory(SolverKind::fgn_fused, r.at_end, Backend::cuda) : layers, r.free_bytes,
                 r.total_bytes, r.what);
  return true;
}

void require_device_memory(const Context& ctx, SolverKind solver, const Scene& scene, const ParticleCounts& counts,
                           std::int64_t start_step) {
  if (ctx.backend() != Backend::cuda) return;
  const DeviceRun r = device_run(scene, counts, start_step);
  require_memory(estimate_memory(solver, r.at_end, Backend::cuda), r.free_bytes, r.total_bytes, r.what);
}

}  // namespace fgn
