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
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::mps::AssembleOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::mps::InitialGuessOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::mps::ScatterPressureOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::mps::PressureGradientOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::mps::ApplyPressureOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::KeepInsideOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::ScatterKeptOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::GatherFluidOp)
FGN_DEFINE_CUDA_MAX(fgn::detail::HealthOp)
FGN_DEFINE_CUDA_COUNT(fgn::detail::FlagCountOp)
