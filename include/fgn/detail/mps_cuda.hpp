// CUDA launchers of the MPS operations that run a warp per row instead of a thread per row
// (coalesced reads of the neighbour list and coalesced writes of the matrix entries).
#pragma once

#include "fgn/context.hpp"
#include "fgn/detail/mps_ops.hpp"

namespace fgn::detail::cuda {
void assemble_rows(Context& ctx, std::uint32_t rows, const mps::AssembleOp& op);
}
