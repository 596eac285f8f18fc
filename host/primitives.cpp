#include "fgn/detail/primitives.hpp"

#include "fgn/detail/runtime.hpp"

namespace fgn::detail {

std::uint32_t exclusive_scan(Context& ctx, const std::uint32_t* in, std::uint32_t* out, std::size_t n) {
  if (n == 0) return 0;
  if (ctx.is_cuda()) {
    FGN_CUDA_CALL(cuda::exclusive_scan_async(ctx, in, out, n));
    auto* staged = static_cast<std::uint32_t*>(ctx.host_staging(2 * sizeof(std::uint32_t)));
    copy_bytes(staged, MemorySpace::host, out + n - 1, MemorySpace::device, sizeof(std::uint32_t), ctx.stream());
    copy_bytes(staged + 1, MemorySpace::host, in + n - 1, MemorySpace::device, sizeof(std::uint32_t), ctx.stream());
    ctx.synchronize();
    return staged[0] + staged[1];
  }
  std::uint32_t run = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const std::uint32_t v = in[i];
    out[i] = run;
    run += v;
  }
  return run;
}

}  // namespace fgn::detail
