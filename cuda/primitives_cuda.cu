#include "device_primitives.cuh"
#include "fgn/detail/primitives.hpp"

namespace fgn::detail::cuda {

void exclusive_scan_async(Context& ctx, const std::uint32_t* in, std::uint32_t* out, std::size_t n) {
  exclusive_sum_async(ctx, in, out, n);
}

}  // namespace fgn::detail::cuda
