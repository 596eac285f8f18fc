#include "fgn/detail/primitives.hpp"

#include <algorithm>

#include <omp.h>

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

namespace {

// One stable counting-sort pass by the digit (key >> shift) & (buckets − 1). The input is cut into
// slices, each counted and placed in order by one thread; a digit's outputs are laid out slice by
// slice, so the pass is stable on any number of threads. `hist` holds slices × buckets counts.
void counting_pass(const std::uint32_t* keys_in, std::uint32_t* keys_out, const std::uint32_t* values_in,
                   std::uint32_t* values_out, std::size_t n, int shift, std::uint32_t buckets, std::uint32_t* hist,
                   int slices) {
  const std::uint32_t mask = buckets - 1;
  const std::size_t slice = (n + static_cast<std::size_t>(slices) - 1) / static_cast<std::size_t>(slices);
#pragma omp parallel for schedule(static, 1) num_threads(slices)
  for (int t = 0; t < slices; ++t) {
    const std::size_t begin = std::min(n, slice * static_cast<std::size_t>(t)), end = std::min(n, begin + slice);
    std::uint32_t* h = hist + static_cast<std::size_t>(t) * buckets;
    std::fill(h, h + buckets, 0u);
    for (std::size_t i = begin; i < end; ++i) ++h[(keys_in[i] >> shift) & mask];
  }
  std::uint32_t run = 0;
  for (std::uint32_t d = 0; d < buckets; ++d) {
    for (int t = 0; t < slices; ++t) {
      std::uint32_t& c = hist[static_cast<std::size_t>(t) * buckets + d];
      const std::uint32_t count = c;
      c = run;
      run += count;
    }
  }
#pragma omp parallel for schedule(static, 1) num_threads(slices)
  for (int t = 0; t < slices; ++t) {
    const std::size_t begin = std::min(n, slice * static_cast<std::size_t>(t)), end = std::min(n, begin + slice);
    std::uint32_t* h = hist + static_cast<std::size_t>(t) * buckets;
    for (std::size_t i = begin; i < end; ++i) {
      const std::uint32_t k = keys_in[i];
      const std::uint32_t at = h[(k >> shift) & mask]++;
      keys_out[at] = k;
      values_out[at] = values_in[i];
    }
  }
}

}  // namespace

void sort_pairs(Context& ctx, const std::uint32_t* keys_in, std::uint32_t* keys_out, const std::uint32_t* values_in,
                std::uint32_t* values_out, std::size_t n, int key_bits) {
  if (n == 0) return;
  if (ctx.is_cuda()) {
    FGN_CUDA_CALL(cuda::sort_pairs_async(ctx, keys_in, keys_out, values_in, values_out, n, key_bits));
    return;
  }
  // A least-significant-digit radix sort: passes of at most 16 bits, each a stable counting sort, so
  // the result is the stable sort by key. The passes alternate between the outputs and a scratch
  // pair, ending on the outputs.
  const int bits = std::clamp(key_bits, 1, 32);
  const int passes = (bits + 15) / 16;
  const int digit = (bits + passes - 1) / passes;
  const std::uint32_t buckets = 1u << digit;
  const int slices =
      static_cast<int>(std::clamp<std::size_t>(n / 65536, 1, static_cast<std::size_t>(omp_get_max_threads())));
  const std::size_t hist_words = static_cast<std::size_t>(slices) * buckets;
  const std::size_t tmp_words = passes > 1 ? 2 * n : 0;
  auto* scratch = static_cast<std::uint32_t*>(ctx.scratch((hist_words + tmp_words) * sizeof(std::uint32_t)));
  std::uint32_t* hist = scratch;
  std::uint32_t* tmp_keys = scratch + hist_words;
  std::uint32_t* tmp_values = tmp_keys + n;
  const std::uint32_t* k_in = keys_in;
  const std::uint32_t* v_in = values_in;
  for (int p = 0; p < passes; ++p) {
    // Pass p writes the outputs when passes − p is odd, the scratch pair otherwise.
    const bool to_out = (passes - p) % 2 == 1;
    std::uint32_t* k_out = to_out ? keys_out : tmp_keys;
    std::uint32_t* v_out = to_out ? values_out : tmp_values;
    counting_pass(k_in, k_out, v_in, v_out, n, p * digit, buckets, hist, slices);
    k_in = k_out;
    v_in = v_out;
  }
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
