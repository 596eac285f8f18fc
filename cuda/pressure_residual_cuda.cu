// CUDA kernels of the pressure net's residual loss term (include/fgn/detail/pressure_residual_ops.hpp),
// one thread per node or row.
#include "fgn/detail/pressure_residual_ops.hpp"
#include "parallel_cuda.cuh"

FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::residual::NodePressureOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::residual::ResidualRowOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::residual::AddResidualGradientOp)
