#include "device_primitives.cuh"
#include "fgn/detail/primitives.hpp"

namespace fgn::detail::cuda {

void exclusive_scan_async(Context& ctx, const std::uint32_t* in, std::uint32_t* out, std::size_t n) {
  exclusive_sum_async(ctx, in, out, n);
}

void sort_pairs_async(Context& ctx, const std::uint32_t* keys_in, std::uint32_t* keys_out,
                      const std::uint32_t* values_in, std::uint32_t* values_out, std::size_t n, int key_bits) {
  sort_pairs_async<std::uint32_t, std::uint32_t>(ctx, keys_in, keys_out, values_in, values_out, n, key_bits);
}

namespace {
__global__ void bin_starts_kernel(const std::uint32_t* __restrict__ keys, std::uint32_t n, std::uint32_t bins,
                                  std::uint32_t* __restrict__ first) {
  const std::uint32_t b = blockIdx.x * blockDim.x + threadIdx.x;
  if (b > bins) return;
  std::uint32_t lo = 0, hi = n;
  while (lo < hi) {
    const std::uint32_t mid = lo + (hi - lo) / 2;
    if (keys[mid] < b) {
      lo = mid + 1;
    } else {
      hi = mid;
    }
  }
  first[b] = lo;
}
}  // namespace

void bin_starts_async(Context& ctx, const std::uint32_t* sorted_keys, std::size_t n, std::uint32_t bins,
                      std::uint32_t* first) {
  cudaStream_t s = to_stream(ctx.stream());
  bin_starts_kernel<<<grid_size(std::size_t{bins} + 1, 256), 256, 0, s>>>(sorted_keys, static_cast<std::uint32_t>(n),
                                                                           bins, first);
  FGN_CUDA_CHECK_LAUNCH(s);
}

}  // namespace fgn::detail::cuda
