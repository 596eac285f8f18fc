// Fused node-network inference (fgn/nn/fused.hpp): a warp per node, lanes over the 64 embedding
// columns (two each), the MLP weights staged once per block in shared memory, transposed so that the
// lanes of a warp read consecutive words (no bank conflicts) while the input value is a broadcast.
// Blocks stride over the nodes. Every output element has one writer; no atomics.
#include <algorithm>

#include "cuda_check.cuh"
#include "fgn/detail/nn_fused_cuda.hpp"

namespace fgn::detail::cuda {

namespace {

constexpr int L = fused_latent;
constexpr int kWarp = 32;
constexpr int kThreads = fused_warps * kWarp;

// The transposed weights of one MLP in shared memory: w1t[c * hidden + u], b1[u], w2t[u * out + o], b2[o].
struct SharedMlp {
  float* w1t;
  float* b1;
  float* w2t;
  float* b2;
};

// Device-side twin of fused_mlp_floats (host inline functions are not callable in kernels).
__device__ inline int mlp_size(const FusedMlp& m) { return m.in * m.hidden + m.hidden + m.hidden * m.out + m.out; }

__device__ SharedMlp stage_mlp(const FusedMlp& m, float* base) {
  SharedMlp s;
  s.w1t = base;
  s.b1 = s.w1t + m.in * m.hidden;
  s.w2t = s.b1 + m.hidden;
  s.b2 = s.w2t + m.hidden * m.out;
  for (int k = threadIdx.x; k < m.in * m.hidden; k += blockDim.x) {
    const int u = k / m.in, c = k % m.in;  // coalesced global read of W1(u, c)
    s.w1t[c * m.hidden + u] = m.w1[k];
  }
  for (int k = threadIdx.x; k < m.hidden; k += blockDim.x) s.b1[k] = m.b1[k];
  for (int k = threadIdx.x; k < m.hidden * m.out; k += blockDim.x) {
    const int o = k / m.hidden, u = k % m.hidden;
    s.w2t[u * m.out + o] = m.w2[k];
  }
  for (int k = threadIdx.x; k < m.out; k += blockDim.x) s.b2[k] = m.b2[k];
  return s;
}

// hidden[u] = relu(b1[u] + Σ_c W1(u, c) x[c]) for the warp's input x (shared), u over the lanes.
__device__ inline void hidden_layer(const FusedMlp& m, const SharedMlp& s, const float* x, float* hidden, int lane) {
  for (int u = lane; u < m.hidden; u += kWarp) {
    float acc = s.b1[u];
    for (int c = 0; c < m.in; ++c) acc = fmaf(s.w1t[c * m.hidden + u], x[c], acc);
    hidden[u] = fmaxf(acc, 0.f);
  }
}

// y[o] = b2[o] + Σ_u W2(o, u) hidden[u].
__device__ inline float output_unit(const FusedMlp& m, const SharedMlp& s, const float* hidden, int o) {
  float acc = s.b2[o];
  for (int u = 0; u < m.hidden; ++u) acc = fmaf(s.w2t[u * m.out + o], hidden[u], acc);
  return acc;
}

constexpr int enc_scratch = fused_encoder_scratch;
constexpr int layer_scratch = fused_layer_scratch;
static_assert(layer_scratch == 2 * L + L + L, "per warp: [h | M], hidden, h_new");

__global__ void __launch_bounds__(kThreads) encoder_kernel(FusedMlp enc, const float* f, std::uint32_t n, float* h) {
  extern __shared__ float smem[];
  const SharedMlp s = stage_mlp(enc, smem);
  float* scratch = smem + mlp_size(enc);
  __syncthreads();
  const int warp = threadIdx.x / kWarp, lane = threadIdx.x % kWarp;
  float* x = scratch + warp * enc_scratch;
  float* hid = x + fused_max_inputs;
  for (std::uint32_t i = blockIdx.x * fused_warps + warp; i < n; i += gridDim.x * fused_warps) {
    if (lane < enc.in) x[lane] = f[static_cast<std::size_t>(i) * enc.in + lane];
    __syncwarp();
    hidden_layer(enc, s, x, hid, lane);
    __syncwarp();
    for (int o = lane; o < L; o += kWarp) h[static_cast<std::size_t>(i) * L + o] = output_unit(enc, s, hid, o);
    __syncwarp();
  }
}

struct LayerArgs {
  FusedMlp upd, dec;
  bool decode = false, residual = true;
  std::uint32_t rows = 0;  // nodes visited
  const std::uint32_t* offsets = nullptr;
  const std::uint32_t* src = nullptr;
  const float* weight = nullptr;
  const float* h = nullptr;
  float* h_out = nullptr;
  float* out = nullptr;
};

__global__ void __launch_bounds__(kThreads) layer_kernel(LayerArgs a) {
  extern __shared__ float smem[];
  const SharedMlp su = stage_mlp(a.upd, smem);
  float* next = smem + mlp_size(a.upd);
  SharedMlp sd{};
  if (a.decode) {
    sd = stage_mlp(a.dec, next);
    next += mlp_size(a.dec);
  }
  __syncthreads();
  const int warp = threadIdx.x / kWarp, lane = threadIdx.x % kWarp;
  float* x = next + warp * layer_scratch;  // [h_i | M_i]
  float* hid = x + 2 * L;
  float* hn = hid + L;
  for (std::uint32_t i = blockIdx.x * fused_warps + warp; i < a.rows; i += gridDim.x * fused_warps) {
    // Kernel-weighted mean of the in-neighbours' embeddings (eqs. 6–7), columns lane and lane + 32.
    float m0 = 0.f, m1 = 0.f, ws = 0.f;
    for (std::uint32_t e = a.offsets[i]; e < a.offsets[i + 1]; ++e) {
      const float w = a.weight[e];
      const float* hj = a.h + static_cast<std::size_t>(a.src[e]) * L;
      ws += w;
      m0 = fmaf(w, hj[lane], m0);
      m1 = fmaf(w, hj[lane + kWarp], m1);
    }
    const float* hi = a.h + static_cast<std::size_t>(i) * L;
    x[lane] = hi[lane];
    x[lane + kWarp] = hi[lane + kWarp];
    x[L + lane] = ws != 0.f ? m0 / ws : 0.f;  // divided, as the layer-by-layer forward does
    x[L + lane + kWarp] = ws != 0.f ? m1 / ws : 0.f;
    __syncwarp();
    // Update Φ([h_i, M_i]) (eq. 8), plus the residual.
    hidden_layer(a.upd, su, x, hid, lane);
    __syncwarp();
    for (int o = lane; o < L; o += kWarp) {
      const float v = output_unit(a.upd, su, hid, o) + (a.residual ? x[o] : 0.f);
      if (a.decode) {
        hn[o] = v;
      } else {
        a.h_out[static_cast<std::size_t>(i) * L + o] = v;
      }
    }
    if (a.decode) {
      // Decoder γ(h_i) (eq. 9).
      __syncwarp();
      hidden_layer(a.dec, sd, hn, hid, lane);
      __syncwarp();
      if (lane < a.dec.out) a.out[static_cast<std::size_t>(i) * a.dec.out + lane] = output_unit(a.dec, sd, hid, lane);
    }
    __syncwarp();
  }
}

unsigned blocks_for(std::uint32_t rows) {
  static int sms = [] {
    int dev = 0, n = 0;
    FGN_CUDA_CHECK(cudaGetDevice(&dev));
    FGN_CUDA_CHECK(cudaDeviceGetAttribute(&n, cudaDevAttrMultiProcessorCount, dev));
    return n;
  }();
  const std::uint32_t needed = (rows + fused_warps - 1) / fused_warps;
  return static_cast<unsigned>(std::max<std::uint32_t>(1, std::min<std::uint32_t>(needed, 8u * sms)));
}

}  // namespace

void fused_encoder(Context& ctx, const FusedMlp& enc, const float* features, std::uint32_t n, float* h) {
  if (n == 0) return;
  const cudaStream_t s = to_stream(ctx.stream());
  encoder_kernel<<<blocks_for(n), kThreads, fused_encoder_smem(enc), s>>>(enc, features, n, h);
  FGN_CUDA_CHECK_LAUNCH(s);
}

void fused_layer(Context& ctx, const FusedMlp& upd, const FusedMlp* dec, bool residual, std::uint32_t n,
                 std::uint32_t rows, const std::uint32_t* offsets, const std::uint32_t* src, const float* weight,
                 const float* h, float* h_out, float* out) {
  LayerArgs a;
  a.upd = upd;
  a.decode = dec != nullptr;
  if (dec) a.dec = *dec;
  a.residual = residual;
  a.rows = dec ? rows : n;
  a.offsets = offsets;
  a.src = src;
  a.weight = weight;
  a.h = h;
  a.h_out = h_out;
  a.out = out;
  if (a.rows == 0) return;
  const cudaStream_t s = to_stream(ctx.stream());
  layer_kernel<<<blocks_for(a.rows), kThreads, fused_layer_smem(upd, dec), s>>>(a);
  FGN_CUDA_CHECK_LAUNCH(s);
}

}  // namespace fgn::detail::cuda
