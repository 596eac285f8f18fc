// The memory a run's solver holds, estimated from its particle counts before anything is allocated,
// so that a scene too large for the GPU is refused up front with the estimate and the free memory
// (the solvers' constructors do this on the CUDA backend).
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>

#include "fgn/context.hpp"
#include "fgn/error.hpp"
#include "fgn/particles.hpp"
#include "fgn/scene.hpp"

namespace fgn {

// A run refused because its estimate exceeds the GPU's free memory.
class OutOfDeviceMemory : public Error {
 public:
  using Error::Error;
};

// fgn: the FGN solver with its networks run layer by layer; fgn_fused: with its node networks run
// through the fused GPU kernels (FgnSolver::set_fused_inference), which hold about half the device
// memory (on the CPU the same as fgn).
enum class SolverKind { mps, fgn, fgn_fused };
const char* to_string(SolverKind solver);

struct MemoryEstimate {
  SolverKind solver = SolverKind::mps;
  std::size_t particles = 0, fluid = 0;
  std::size_t bytes = 0;  // the solver's peak, allocation_stats measure
};

// bytes = per_particle · particles + per_fluid · fluid on `backend`, with coefficients measured on
// the solvers' own peaks (host/memory_estimate.cpp says where; tests/test_memory_estimate.cpp checks
// them on other scenes). The FGN solver holds more on the GPU, whose layer-by-layer inference keeps
// every layer's activations, than on the CPU, which streams the node networks; the fused GPU
// inference holds less. The FGN coefficients are those of the shipped model's architecture.
MemoryEstimate estimate_memory(SolverKind solver, const ParticleCounts& counts, Backend backend);

// Throws OutOfDeviceMemory, naming `what` (the scene), the estimate with a margin of 25 %, and the
// free and total memory, when the margin-inflated estimate exceeds `free_bytes`.
void require_memory(const MemoryEstimate& e, std::size_t free_bytes, std::size_t total_bytes, const std::string& what);

// On the CUDA backend: require_memory with the device's free memory now for a run of `scene` that
// starts from `counts` after `start_step` steps, with the fluid its emitters let in up to the scene's
// run.steps; the message names the scene's file. Nothing on the CPU.
void require_device_memory(const Context& ctx, SolverKind solver, const Scene& scene, const ParticleCounts& counts,
                           std::int64_t start_step);

// The FGN solver's choice on the CUDA backend: false when the layer-by-layer inference fits the
// free memory (or on the CPU); true when only the fused inference fits and `can_fuse` (the model's
// node networks have fused kernels); otherwise OutOfDeviceMemory, with the estimate of the mode that
// comes closest.
bool fgn_needs_fused_inference(const Context& ctx, const Scene& scene, const ParticleCounts& counts,
                               std::int64_t start_step, bool can_fuse);

}  // namespace fgn
