#include "fgn/detail/primitives.hpp"

#include <algorithm>
#include <numeric>
#include <vector>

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

void sort_pairs(Context& ctx, const std::uint32_t* keys_in, std::uint32_t* keys_out, const std::uint32_t* values_in,
                std::uint32_t* values_out, std::size_t n, [[maybe_unused]] int key_bits) {
  if (n == 0) return;
  if (ctx.is_cuda()) {
    FGN_CUDA_CALL(cuda::sort_pairs_async(ctx, keys_in, keys_out, values_in, values_out, n, key_bits));
    return;
  }
  std::vector<std::size_t> order(n);
  std::iota(order.begin(), order.end(), std::size_t{0});
  std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return keys_in[a] < keys_in[b]; });
  std::vector<std::uint32_t> k(n), v(n);
  for (std::size_t i = 0; i < n; ++i) {
    k[i] = keys_in[order[i]];
    v[i] = values_in[order[i]];
  }
  std::copy(k.begin(), k.end(), keys_out);
  std::copy(v.begin(), v.end(), values_out);
}

void bin_starts(Context& ctx, const std::uint32_t* sorted_keys, std::size_t n, std::uint32_t bins,
                std::uint32_t* first) {
  if (ctx.is_cuda()) {
    FGN_CUDA_CALL(cuda::bin_starts_async(ctx, sorted_keys, n, bins, first));
    return;
  }
  std::size_t k = 0;
  for (std::uint32_t b = 0; b <= bins; ++b) {
    while (k < n && sorted_keys[k] < b) ++k;
    first[b] = static_cast<std::uint32_t>(k);
  }
}

}  // namespace fgn::detail
