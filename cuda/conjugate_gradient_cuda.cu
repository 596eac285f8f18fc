// CUDA kernels of the conjugate-gradient solver (host/conjugate_gradient.cpp drives them).
// Per iteration: spmv_kernel (a warp per row) and update_kernel (the fused vector updates and the three
// dot products). Dot products are reduced deterministically: each block writes its partial sums, the
// last block to finish adds them in block order (no floating-point atomics), so a rerun on the same
// input gives bit-identical pressures. sum_terms (the distributed solve's and the training residual's
// sums) adds per-block partials in block order in the same way.
#include <cub/block/block_reduce.cuh>

#include "cuda_check.cuh"
#include "fgn/detail/cg_cuda.hpp"

namespace fgn::detail::cuda {

namespace {

constexpr unsigned threads = 256;
constexpr unsigned warps_per_block = threads / 32;

__device__ __forceinline__ CgSums add(const CgSums& a, const CgSums& b) {
  return {a.gamma + b.gamma, a.delta + b.delta, a.rho + b.rho, a.extra + b.extra};
}

struct SumOp {
  __device__ __forceinline__ CgSums operator()(const CgSums& a, const CgSums& b) const { return add(a, b); }
};

// Block-reduces `local`; the last block of the grid to arrive reduces all blocks' partials in block
// order and returns true in its thread 0 with the grid total in `total`.
__device__ bool grid_reduce(CgSums local, double* partials, unsigned int* counter, CgSums& total) {
  using Reduce = cub::BlockReduce<CgSums, threads>;
  __shared__ typename Reduce::TempStorage temp;
  __shared__ bool last;
  const CgSums block = Reduce(temp).Reduce(local, SumOp{});
  if (threadIdx.x == 0) {
    double* slot = partials + 4 * blockIdx.x;
    slot[0] = block.gamma;
    slot[1] = block.delta;
    slot[2] = block.rho;
    slot[3] = block.extra;
    __threadfence();
    // atomicInc wraps to 0 after the last block, leaving the counter ready for the next kernel.
    last = atomicInc(counter, gridDim.x - 1) == gridDim.x - 1;
  }
  __syncthreads();
  if (!last) return false;
  __threadfence();
  CgSums acc{};
  for (unsigned b = threadIdx.x; b < gridDim.x; b += blockDim.x) {
    const double* slot = partials + 4 * b;
    acc = add(acc, CgSums{__ldcg(slot), __ldcg(slot + 1), __ldcg(slot + 2), __ldcg(slot + 3)});
  }
  __syncthreads();  // temp storage is reused
  total = Reduce(temp).Reduce(acc, SumOp{});
  return threadIdx.x == 0;
}

// out = A in, a warp per row. With a status pointer, returns at once after convergence.
__global__ void __launch_bounds__(threads)
    spmv_kernel(SparseRowsView a, const double* __restrict__ in, double* __restrict__ out, const CgStatus* status) {
  if (status && status->done) return;
  const unsigned lane = threadIdx.x & 31u;
  const std::uint32_t row = blockIdx.x * warps_per_block + (threadIdx.x >> 5);
  if (row >= a.rows) return;
  const std::uint32_t start = a.row_start[row], len = a.row_len[row];
  double s = 0.0;
  for (std::uint32_t k = lane; k < len; k += 32)
    s += static_cast<double>(__ldg(a.vals + start + k)) * __ldg(in + __ldg(a.cols + start + k));
#pragma unroll
  for (int off = 16; off > 0; off >>= 1) s += __shfl_down_sync(0xffffffffu, s, off);
  if (lane == 0) out[row] = a.diag[row] * in[row] - s;
}

void spmv_async(cudaStream_t stream, const SparseRowsView& a, const double* in, double* out, const CgStatus* status) {
  spmv_kernel<<<grid_size(a.rows, warps_per_block), threads, 0, stream>>>(a, in, out, status);
  FGN_CUDA_CHECK_LAUNCH(stream);
}

// r = b − A x (A x is in n), u = M⁻¹ r, zeroed recurrence vectors; (b, b) reduced into the status.
__global__ void __launch_bounds__(threads)
    setup_residual_kernel(SparseRowsView a, const double* __restrict__ b, CgVectors v, bool jacobi) {
  const std::uint32_t i = blockIdx.x * threads + threadIdx.x;
  CgSums local{};
  if (i < a.rows) {
    const double dinv = jacobi ? 1.0 / a.diag[i] : 1.0;
    v.dinv[i] = dinv;
    const double r = b[i] - v.n[i];
    v.r[i] = r;
    v.u[i] = dinv * r;
    v.z[i] = v.q[i] = v.s[i] = v.p[i] = 0.0;
    local.extra = b[i] * b[i];
  }
  CgSums total;
  if (grid_reduce(local, v.partials, v.counter, total)) v.status->b_norm2 = total.extra;
}

// m = M⁻¹ w (w = A u is in w) and the scalars of iteration 0; decides whether x is already good enough.
__global__ void __launch_bounds__(threads)
    setup_scalars_kernel(std::uint32_t rows, CgVectors v, double tolerance, bool relative) {
  const std::uint32_t i = blockIdx.x * threads + threadIdx.x;
  CgSums local{};
  if (i < rows) {
    v.m[i] = v.dinv[i] * v.w[i];
    local = {v.r[i] * v.u[i], v.w[i] * v.u[i], v.r[i] * v.r[i], 0.0};
  }
  CgSums total;
  if (grid_reduce(local, v.partials, v.counter, total)) {
    v.scalars[0] = {total.gamma, total.delta, total.rho, 0.0};
    const double t2 = tolerance * tolerance;
    v.status->threshold2 = relative ? t2 * v.status->b_norm2 : t2;
    v.status->iterations = 0;
    v.status->done = total.rho <= v.status->threshold2 ? 1 : 0;
  }
}

__global__ void __launch_bounds__(threads)
    update_kernel(std::uint32_t rows, CgVectors v, double* __restrict__ x, int it, int max_iterations) {
  if (v.status->done) return;
  double alpha, beta;
  const bool ok = cg_step_lengths(v.scalars, it, alpha, beta);
  const std::uint32_t i = blockIdx.x * threads + threadIdx.x;
  CgSums local{};
  if (ok && i < rows) local = cg_update_row(v, i, alpha, beta, x);
  CgSums total;
  if (grid_reduce(local, v.partials, v.counter, total)) {
    v.scalars[it].alpha = alpha;
    v.scalars[it + 1] = {total.gamma, total.delta, total.rho, 0.0};
    if (!ok) {
      v.status->done = 3;
      return;
    }
    v.status->iterations = it + 1;
    if (total.rho <= v.status->threshold2) {
      v.status->done = 1;
    } else if (it + 1 >= max_iterations) {
      v.status->done = 2;
    }
  }
}

__global__ void __launch_bounds__(threads)
    residual_kernel(std::uint32_t rows, const double* __restrict__ b, CgVectors v) {
  const std::uint32_t i = blockIdx.x * threads + threadIdx.x;
  CgSums local{};
  if (i < rows) {
    const double d = b[i] - v.n[i];
    local.extra = d * d;
  }
  CgSums total;
  if (grid_reduce(local, v.partials, v.counter, total)) v.status->residual2 = total.extra;
}

}  // namespace

void cg_setup_async(Context& ctx, const SparseRowsView& a, const double* b, const double* x, const CgSettings& s,
                    const CgVectors& v) {
  cudaStream_t stream = to_stream(ctx.stream());
  FGN_CUDA_CHECK(cudaMemsetAsync(v.status, 0, sizeof(CgStatus), stream));
  spmv_async(stream, a, x, v.n, nullptr);
  setup_residual_kernel<<<grid_size(a.rows, threads), threads, 0, stream>>>(a, b, v, s.jacobi);
  FGN_CUDA_CHECK_LAUNCH(stream);
  spmv_async(stream, a, v.u, v.w, nullptr);
  setup_scalars_kernel<<<grid_size(a.rows, threads), threads, 0, stream>>>(a.rows, v, s.tolerance, s.relative);
  FGN_CUDA_CHECK_LAUNCH(stream);
}

void cg_iterations_async(Context& ctx, const SparseRowsView& a, double* x, int first, int last, int max_iterations,
                         const CgVectors& v) {
  cudaStream_t stream = to_stream(ctx.stream());
  for (int it = first; it < last; ++it) {
    spmv_async(stream, a, v.m, v.n, v.status);  // n_i = A m_i
    update_kernel<<<grid_size(a.rows, threads), threads, 0, stream>>>(a.rows, v, x, it, max_iterations);
    FGN_CUDA_CHECK_LAUNCH(stream);
  }
}

void cg_residual_async(Context& ctx, const SparseRowsView& a, const double* b, const double* x, const CgVectors& v) {
  cudaStream_t stream = to_stream(ctx.stream());
  spmv_async(stream, a, x, v.n, nullptr);
  residual_kernel<<<grid_size(a.rows, threads), threads, 0, stream>>>(a.rows, b, v);
  FGN_CUDA_CHECK_LAUNCH(stream);
}

// detail::sum_terms: per-block partials over a grid-stride split, then one thread adds them in block
// order.
namespace {

constexpr unsigned sum_threads = 256;
constexpr unsigned sum_max_blocks = 512;

using SumReduce = cub::BlockReduce<double, sum_threads>;

// Block b sums the terms k ≡ b·threads + t (mod gridDim·threads) of its threads, component by
// component, into partial[b].
__global__ void __launch_bounds__(sum_threads) sum_terms_kernel(const CgSums* __restrict__ terms, std::uint32_t n,
                                                                CgSums* __restrict__ partial) {
  __shared__ typename SumReduce::TempStorage temp;
  double g = 0, d = 0, r = 0;
  const std::size_t stride = static_cast<std::size_t>(gridDim.x) * sum_threads;
  for (std::size_t k = static_cast<std::size_t>(blockIdx.x) * sum_threads + threadIdx.x; k < n; k += stride) {
    g += terms[k].gamma;
    d += terms[k].delta;
    r += terms[k].rho;
  }
  const double bg = SumReduce(temp).Sum(g);
  __syncthreads();
  const double bd = SumReduce(temp).Sum(d);
  __syncthreads();
  const double br = SumReduce(temp).Sum(r);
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
