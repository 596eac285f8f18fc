// Device-wide primitives with a CPU twin (CUB on the GPU, sequential loops on the CPU).
#pragma once

#include <cstddef>
#include <cstdint>

#include "fgn/context.hpp"

namespace fgn::detail {

// out[i] = Σ_{k<i} in[k] for i < n; returns Σ in (synchronises).
std::uint32_t exclusive_scan(Context& ctx, const std::uint32_t* in, std::uint32_t* out, std::size_t n);

namespace cuda {
void exclusive_scan_async(Context& ctx, const std::uint32_t* in, std::uint32_t* out, std::size_t n);
}

}  // namespace fgn::detail
