// CUDA kernels of the distributed conjugate-gradient solve (include/fgn/detail/distributed_ops.hpp):
// the row-list operations, one thread per row, and the sum of the rows' dot-product shares (per-block
// partials in a fixed order, then one block adds them in block order: a rerun gives the same bits).
#include <cub/block/block_reduce.cuh>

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

namespace fgn::detail::cuda {
namespace {

constexpr unsigned sum_threads = 256;
constexpr unsigned sum_max_blocks = 512;

using Reduce = cub::BlockReduce<double, sum_threads>;

// Block b sums the terms k ≡ b·threads + t (mod gridDim·threads) of its threads, component by
// component, into partial[b].
__global__ void __launch_bounds__(sum_threads) sum_terms_kernel(const CgSums* __restrict__ terms, std::uint32_t n,
                                                                CgSums* __restrict__ partial) {
  __shared__ typename Reduce::TempStorage temp;
  double g = 0, d = 0, r = 0;
  const std::size_t stride = static_cast<std::size_t>(gridDim.x) * sum_threads;
  for (std::size_t k = static_cast<std::size_t>(blockIdx.x) * sum_threads + threadIdx.x; k < n; k += stride) {
    g += terms[k].gamma;
    d += terms[k].delta;
    r += terms[k].rho;
  }
  const double bg = Reduce(temp).Sum(g);
  __syncthreads();
  const double bd = Reduce(temp).Sum(d);
  __syncthreads();
  const double br = Reduce(temp).Sum(r);
  if (threadIdx.x == 0) partial[blockIdx.x] = {bg, bd, br, 0.0};
}

__global__ void sum_partials_kernel(const CgSums* __restrict__ partial, unsigned blocks, CgSums* __restrict__ out) {
  CgSums s;
  for (unsigned b = 0; b < blocks; ++b) {
    s.gamma += partial[b].gamma;
    s.delta += partial[b].delta;
    s.rho += partial[b].rho;
  }
  *out = s;
}

}  // namespace

CgSums sum_terms(Context& ctx, const CgSums* terms, std::uint32_t n) {
  CgSums host;
  if (n == 0) return host;
  cudaStream_t s = to_stream(ctx.stream());
  const unsigned blocks = std::min(grid_size(n, sum_threads), sum_max_blocks);
  auto* partial = static_cast<CgSums*>(ctx.scratch((blocks + 1) * sizeof(CgSums)));
  sum_terms_kernel<<<blocks, sum_threads, 0, s>>>(terms, n, partial);
  FGN_CUDA_CHECK_LAUNCH(s);
  sum_partials_kernel<<<1, 1, 0, s>>>(partial, blocks, partial + blocks);
  FGN_CUDA_CHECK_LAUNCH(s);
  FGN_CUDA_CHECK(cudaMemcpyAsync(&host, partial + blocks, sizeof(CgSums), cudaMemcpyDeviceToHost, s));
  FGN_CUDA_CHECK(cudaStreamSynchronize(s));
  return host;
}

}  // namespace fgn::detail::cuda
