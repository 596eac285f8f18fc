// CUDA kernels of the MPS step: the operations of include/fgn/detail/mps_ops.hpp and
// include/fgn/detail/particle_ops.hpp, one thread per row (see detail/parallel.hpp).
#include "fgn/detail/mps_ops.hpp"
#include "fgn/detail/particle_ops.hpp"
#include "parallel_cuda.cuh"

FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::mps::ViscosityOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::mps::AdvectOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::mps::CollisionOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::mps::ApplyCollisionOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::mps::DensityDivergenceOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::mps::InitialGuessOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::mps::ScatterPressureOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::mps::PressureGradientOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::mps::ApplyPressureOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::KeepInsideOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::KeepOutsideSinksOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::EmitOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::ForceInflowOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::MoveBoundaryOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::ScatterKeptOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::GatherFluidOp)
FGN_DEFINE_CUDA_MAX(fgn::detail::HealthOp)
FGN_DEFINE_CUDA_COUNT(fgn::detail::FlagCountOp)
FGN_DEFINE_CUDA_COUNT(fgn::detail::ClampSpeedOp)
FGN_DEFINE_CUDA_COUNT(fgn::detail::ContainOp)

#include "fgn/detail/mps_cuda.hpp"

namespace fgn::detail::cuda {

namespace {

// A warp per row: 32 entries at a time; the off-diagonal entries kept are compacted with a ballot, so
// they land in the same order as the CPU's sequential loop writes them.
__global__ void __launch_bounds__(256) assemble_rows_kernel(mps::AssembleOp op, std::uint32_t rows) {
  const unsigned lane = threadIdx.x & 31u;
  const std::uint32_t r = blockIdx.x * 8 + (threadIdx.x >> 5);
  if (r >= rows) return;
  if (!op.unknown[r]) {
    if (lane == 0) op.identity_row(r);
    return;
  }
  const std::uint32_t start = op.nbr.offsets[r], end = op.nbr.offsets[r + 1];
  float sum_w = 0.f;
  std::uint32_t len = 0;
  for (std::uint32_t k0 = start; k0 < end; k0 += 32) {
    const std::uint32_t k = k0 + lane;
    bool keep = false;
    std::uint32_t col = 0;
    float w = 0.f;
    if (k < end) w = op.entry(r, k, keep, col);
    sum_w += w;
    const unsigned mask = __ballot_sync(0xffffffffu, keep);
    if (keep) {
      const std::uint32_t slot = start + len + __popc(mask & ((1u << lane) - 1u));
      op.cols[slot] = col;
      op.vals[slot] = op.c.lap_coef * w;
    }
    len += __popc(mask);
  }
#pragma unroll
  for (int off = 16; off > 0; off >>= 1) sum_w += __shfl_down_sync(0xffffffffu, sum_w, off);
  if (lane == 0) op.finish_row(r, sum_w, len);
}

}  // namespace

void assemble_rows(Context& ctx, std::uint32_t rows, const mps::AssembleOp& op) {
  if (rows == 0) return;
  cudaStream_t s = to_stream(ctx.stream());
  assemble_rows_kernel<<<grid_size(rows, 8), 256, 0, s>>>(op, rows);
  FGN_CUDA_CHECK_LAUNCH(s);
}

}  // namespace fgn::detail::cuda
