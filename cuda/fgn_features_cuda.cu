// CUDA kernels of the network inputs and targets: the operations of include/fgn/detail/fgn_feature_ops.hpp.
#include "fgn/detail/fgn_feature_ops.hpp"
#include "parallel_cuda.cuh"

FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::features::AdvectionFeaturesOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::features::CollisionFeaturesOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::features::PressureFeaturesOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::features::WeightSumOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::features::Vec3TargetOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::features::ScalarTargetOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::features::HasEdgesOp)
