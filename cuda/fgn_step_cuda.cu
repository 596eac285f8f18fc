// CUDA kernels of the FGN update scheme: the operations of include/fgn/detail/fgn_step_ops.hpp.
#include "fgn/detail/fgn_step_ops.hpp"
#include "parallel_cuda.cuh"

FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::fgn_step::AdvectOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::fgn_step::CollideOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::fgn_step::ScatterPressureOp)
