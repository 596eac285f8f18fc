// CUDA launchers of the distributed conjugate-gradient solve's row-list operations
// (include/fgn/detail/distributed_ops.hpp), one thread per row.
#include "fgn/detail/distributed_ops.hpp"
#include "parallel_cuda.cuh"

FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::distributed::SpmvRowsOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::distributed::CgStartRowsOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::distributed::CgStartSumsRowsOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::distributed::CgUpdateRowsOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::distributed::ResidualRowsOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::distributed::GatherRowsOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::distributed::ScatterRowsOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::distributed::PressureToDoubleOp)
FGN_DEFINE_CUDA_FOR_EACH(fgn::detail::distributed::PressureFromDoubleRowsOp)
