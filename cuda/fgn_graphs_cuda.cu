// CUDA kernels that build the FGN graphs: the operations of include/fgn/detail/fgn_graph_ops.hpp.
#include "fgn/detail/fgn_graph_ops.hpp"
#include "parallel_cuda.cuh"

FGN_DEFINE_CUDA_FOR_ENTRIES(fgn::detail::graph::MarkUsedOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::graph::AdvectionNodesOp)
FGN_DEFINE_CUDA_FOR_ENTRIES(fgn::detail::graph::AdvectionEdgesOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::graph::FillOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::graph::IotaOp)
FGN_DEFINE_CUDA_FILTER_ROWS(fgn::detail::graph::ClosePairsOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::graph::CarriedNodesOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::graph::FlagToCountOp)
FGN_DEFINE_CUDA_FOR_ENTRIES(fgn::detail::graph::NodeEdgesOp)
FGN_DEFINE_CUDA_FILTER_ROWS(fgn::detail::graph::CarriedPairsOp)
