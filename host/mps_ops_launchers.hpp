// The CUDA launchers of the MPS step's operations (include/fgn/detail/mps_ops.hpp), declared for the
// host files that run them with detail::parallel_for (defined in cuda/mps_cuda.cu). Private to host/.
#pragma once

#include "fgn/detail/mps_cuda.hpp"
#include "fgn/detail/mps_ops.hpp"
#include "fgn/detail/parallel.hpp"

FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::mps::ViscosityOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::mps::AdvectOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::mps::CollisionOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::mps::ApplyCollisionOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::mps::DensityDivergenceOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::mps::InitialGuessOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::mps::ScatterPressureOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::mps::PressureGradientOp)
FGN_DECLARE_CUDA_FOR_EACH(fgn::detail::mps::ApplyPressureOp)

namespace fgn::detail::mps {
// The pressure equation's rows [0, rows): a warp per row on the GPU (detail/mps_cuda.hpp), a thread
// per row on the CPU.
inline void assemble_rows(Context& ctx, std::uint32_t rows, const AssembleOp& op) {
  if (ctx.is_cuda()) {
    FGN_CUDA_CALL(cuda::assemble_rows(ctx, rows, op));
  } else {
    parallel_for_cpu(rows, op);
  }
}
}  // namespace fgn::detail::mps
