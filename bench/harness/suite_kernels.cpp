// Suite "kernels": the hot kernels, each against the machine limit it is bound by. The limits come
// first — memory bandwidth (a device-to-device copy on the GPU, a STREAM triad on the CPU) and the
// FP32 arithmetic peak (from the device properties on the GPU, a measured FMA loop on the CPU) — then
// every kernel's achieved rate, from a stated model of its minimal work (bytes moved or flops) over
// its median time, as a share of that limit:
//   neighbour search rebuild    bytes  → % of bandwidth
//   MLP throughput              flops  → % of FP32 peak
//   message passing (node net)  flops and bytes (GPU: the fused kernels; both: layer by layer)
//   CG iteration                bytes  → % of bandwidth
#include <omp.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <memory>
#include <random>

#include "cpu_isa.hpp"
#include "fgn/buffer.hpp"
#include "fgn/detail/runtime.hpp"
#include "fgn/fgn_graphs.hpp"
#include "fgn/mps.hpp"
#include "fgn/neighbor_search.hpp"
#include "fgn/nn/fused.hpp"
#include "fgn/nn/networks.hpp"
#include "fgn/particles.hpp"
#include "fgn/scene.hpp"
#include "harness/harness.hpp"

#if FGN_CPU_X86
#include <immintrin.h>
#define FGN_TARGET_AVX2_FMA __attribute__((target("avx2,fma")))
#endif

namespace fgn::bench {
namespace {

using Clock = std::chrono::steady_clock;

double ms_since(Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); }

constexpr double mib = 1024.0 * 1024.0;

// ---- machine limits ----------------------------------------------------------------------------

struct Limits {
  double bandwidth_gbs = 0;    // measured
  std::string bandwidth_how;
  double datasheet_gbs = 0;    // GPU: from the memory clock and bus width (0 on the CPU)
  double peak_gflops = 0;      // FP32
  std::string peak_how;
  nlohmann::json json;
};

// GPU: best of `reps` device-to-device copies of `bytes`, timed with events; read + write bytes.
double gpu_copy_bandwidth(Context& ctx, std::size_t bytes, int reps) {
  Buffer<std::uint8_t> src(bytes, MemorySpace::device), dst(bytes, MemorySpace::device);
  src.fill_zero(ctx.stream());
  dst.fill_zero(ctx.stream());
  void* start = detail::cuda::event_create();
  void* stop = detail::cuda::event_create();
  double best_ms = 1e300;
  for (int r = 0; r < reps + 1; ++r) {  // the first copy warms up
    detail::cuda::event_record(start, ctx.stream());
    detail::copy_bytes(dst.data(), MemorySpace::device, src.data(), MemorySpace::device, bytes, ctx.stream());
    detail::cuda::event_record(stop, ctx.stream());
    const double ms = detail::cuda::event_elapsed_ms(start, stop);
    if (r > 0) best_ms = std::min(best_ms, ms);
  }
  detail::cuda::event_destroy(start);
  detail::cuda::event_destroy(stop);
  return 2.0 * static_cast<double>(bytes) / (best_ms * 1e-3) / 1e9;
}

// CPU: best of `reps` STREAM triads a = b + s c over three arrays of `n` doubles (first touch by the
// threads that use them); two reads and one write per element, write-allocate traffic not counted.
double cpu_triad_bandwidth(std::size_t n, int reps) {
  std::unique_ptr<double[]> a(new double[n]), b(new double[n]), c(new double[n]);
  const auto count = static_cast<std::int64_t>(n);
#pragma omp parallel for schedule(static)
  for (std::int64_t i = 0; i < count; ++i) {
    a[i] = 0.0;
    b[i] = 1.0;
    c[i] = 2.0;
  }
  const double s = 3.0;
  double best_ms = 1e300;
  for (int r = 0; r < reps + 1; ++r) {
    const auto t0 = Clock::now();
#pragma omp parallel for schedule(static)
    for (std::int64_t i = 0; i < count; ++i) a[i] = b[i] + s * c[i];
    const double ms = ms_since(t0);
    if (r > 0) best_ms = std::min(best_ms, ms);
  }
  volatile double keep = a[n / 2];
  (void)keep;
  return 3.0 * sizeof(double) * static_cast<double>(n) / (best_ms * 1e-3) / 1e9;
}

// K independent chains acc = acc · m + c of one vector width: enough accumulators to cover the
// latency of the FMA units. Each returns a value that depends on every chain (nothing is optimised
// away); the chains converge to c / (1 − m) = 1, so no denormals or overflow.
constexpr int fma_chains = 12;
constexpr float fma_m = 0.9999999f, fma_c = 1e-7f;

#if FGN_CPU_X86
FGN_TARGET_AVX512 float fma_loop_avx512(std::int64_t iters) {
  __m512 acc[fma_chains];
  const __m512 m = _mm512_set1_ps(fma_m), c = _mm512_set1_ps(fma_c);
  for (int k = 0; k < fma_chains; ++k) acc[k] = _mm512_set1_ps(1e-3f * static_cast<float>(k));
  for (std::int64_t i = 0; i < iters; ++i)
    for (int k = 0; k < fma_chains; ++k) acc[k] = _mm512_fmadd_ps(acc[k], m, c);
  __m512 s = acc[0];
  for (int k = 1; k < fma_chains; ++k) s = _mm512_add_ps(s, acc[k]);
  alignas(64) float lanes[16];
  _mm512_store_ps(lanes, s);
  float t = 0.f;
  for (float v : lanes) t += v;
  return t;
}

FGN_TARGET_AVX2_FMA float fma_loop_avx2(std::int64_t iters) {
  __m256 acc[fma_chains];
  const __m256 m = _mm256_set1_ps(fma_m), c = _mm256_set1_ps(fma_c);
  for (int k = 0; k < fma_chains; ++k) acc[k] = _mm256_set1_ps(1e-3f * static_cast<float>(k));
  for (std::int64_t i = 0; i < iters; ++i)
    for (int k = 0; k < fma_chains; ++k) acc[k] = _mm256_fmadd_ps(acc[k], m, c);
  __m256 s = acc[0];
  for (int k = 1; k < fma_chains; ++k) s = _mm256_add_ps(s, acc[k]);
  alignas(32) float lanes[8];
  _mm256_store_ps(lanes, s);
  float t = 0.f;
  for (float v : lanes) t += v;
  return t;
}
#endif

// 16-byte vectors: a multiply and an add per lane (the build does not contract a·b + c).
float fma_loop_generic(std::int64_t iters) {
  typedef float V4 __attribute__((vector_size(16)));
  V4 acc[fma_chains];
  const V4 m = {fma_m, fma_m, fma_m, fma_m}, c = {fma_c, fma_c, fma_c, fma_c};
  for (int k = 0; k < fma_chains; ++k) acc[k] = V4{} + 1e-3f * static_cast<float>(k);
  for (std::int64_t i = 0; i < iters; ++i)
    for (int k = 0; k < fma_chains; ++k) acc[k] = acc[k] * m + c;
  V4 s = acc[0];
  for (int k = 1; k < fma_chains; ++k) s += acc[k];
  return s[0] + s[1] + s[2] + s[3];
}

int fma_lanes(detail::cpu::Isa isa) {
  switch (isa) {
    case detail::cpu::Isa::avx512: return 16;
    case detail::cpu::Isa::avx2: return 8;
    default: return 4;
  }
}

float fma_loop(detail::cpu::Isa isa, std::int64_t iters) {
#if FGN_CPU_X86
  if (isa == detail::cpu::Isa::avx512) return fma_loop_avx512(iters);
  if (isa == detail::cpu::Isa::avx2) return fma_loop_avx2(iters);
#endif
  return fma_loop_generic(iters);
}

// Milliseconds of one parallel run of the loop on every OpenMP thread.
double time_fma(detail::cpu::Isa isa, std::int64_t iters, float& sink) {
  const auto t0 = Clock::now();
  float s = 0.f;
#pragma omp parallel reduction(+ : s)
  s += fma_loop(isa, iters);
  const double ms = ms_since(t0);
  sink += s;
  return ms;
}

// CPU FP32 peak: the loop sized from the best of a few single-thread runs to take about `target_ms`,
// then the best of `reps` runs on every thread. (Sizing from the best run keeps a run stalled by
// another process from leaving the loop so short that the fork and join of the threads dominate.)
double cpu_fma_peak(detail::cpu::Isa isa, double target_ms, int reps, int& threads) {
  threads = omp_get_max_threads();
  float sink = 0.f;
  const std::int64_t probe = 1 << 16;
  double probe_ms = 1e300;
  for (int r = 0; r < 5; ++r) {
    const auto t0 = Clock::now();
    sink += fma_loop(isa, probe);
    probe_ms = std::min(probe_ms, ms_since(t0));
  }
  const auto iters = std::max<std::int64_t>(
      probe, static_cast<std::int64_t>(static_cast<double>(probe) * target_ms / std::max(probe_ms, 1e-6)));
  double best_ms = 1e300;
  for (int r = 0; r < reps + 1; ++r) best_ms = std::min(best_ms, time_fma(isa, iters, sink));
  volatile float keep = sink;
  (void)keep;
  const double flops = 2.0 * static_cast<double>(threads) * static_cast<double>(iters) * fma_chains * fma_lanes(isa);
  return flops / (best_ms * 1e-3) / 1e9;
}

Limits measure_limits(Context& ctx, const Options& o) {
  Limits L;
  const int reps = 10;
  if (ctx.is_cuda()) {
    const std::size_t bytes = static_cast<std::size_t>((o.quick ? 32 : 512) * mib);
    L.bandwidth_gbs = gpu_copy_bandwidth(ctx, bytes, reps);
    const detail::cuda::DevicePeak p = detail::cuda::device_peak();
    L.datasheet_gbs = p.memory_gbs;
    L.bandwidth_how = "measured: device-to-device copy of " + fmt(bytes / mib) + " MiB, read + write bytes, best of " +
                      std::to_string(reps) + " (from the device attributes: " + fmt(p.memory_clock_mhz) + " MHz memory × 2 × " +
                      std::to_string(p.memory_bus_bits) + "-bit bus = " + fmt(p.memory_gbs) + " GB/s)";
    L.peak_gflops = p.fp32_gflops;
    L.peak_how = "from the device properties: " + std::to_string(p.sm_count) + " SMs × " + fmt(p.clock_mhz) + " MHz × " +
                 std::to_string(p.fp32_lanes_per_sm) + " FP32 lanes (sm_" + std::to_string(p.cc_major) +
                 std::to_string(p.cc_minor) + ") × 2 flops per FMA";
    L.json = {{"bandwidth_method", "cuda_d2d_copy"},   {"copy_mib", bytes / mib},
              {"memory_clock_mhz", p.memory_clock_mhz}, {"memory_bus_bits", p.memory_bus_bits},
              {"datasheet_gbs", p.memory_gbs},          {"peak_method", "device_properties"},
              {"sm_count", p.sm_count},                 {"clock_mhz", p.clock_mhz},
              {"fp32_lanes_per_sm", p.fp32_lanes_per_sm}, {"compute_capability", std::to_string(p.cc_major) + "." + std::to_string(p.cc_minor)}};
  } else {
    const std::size_t array_mib = o.quick ? 64 : 512;
    const std::size_t n = static_cast<std::size_t>(array_mib * mib) / sizeof(double);
    L.bandwidth_gbs = cpu_triad_bandwidth(n, reps);
    const long llc = sysconf(_SC_LEVEL3_CACHE_SIZE);
    const int threads = omp_get_max_threads();
    L.bandwidth_how = "measured: OpenMP STREAM triad over 3 arrays of " + std::to_string(array_mib) + " MiB, " +
                      std::to_string(threads) + " threads, best of " + std::to_string(reps) +
                      "; read + write bytes, write-allocate not counted";
    if (llc > 0) {
      L.bandwidth_how += " (last-level cache reported: " + fmt(llc / mib) + " MiB";
      if (static_cast<double>(llc) > 0.5 * 3 * array_mib * mib) L.bandwidth_how += ", not much smaller: cache hits may raise the figure";
      L.bandwidth_how += ")";
    }
    const detail::cpu::Isa isa = detail::cpu::isa_in_use();
    // Many short runs: on a shared machine the best of them is the one that ran undisturbed.
    const int fma_reps = o.quick ? 30 : 20;
    int fma_threads = 0;
    L.peak_gflops = cpu_fma_peak(isa, o.quick ? 2.0 : 20.0, fma_reps, fma_threads);
    L.peak_how = "measured (not a datasheet peak): " + std::to_string(fma_chains) + " independent " +
                 (isa == detail::cpu::Isa::generic ? std::string("multiply-add") : std::string("FMA")) + " chains of " +
                 std::to_string(fma_lanes(isa)) + " floats (" + detail::cpu::to_string(isa) + ") per thread, " +
                 std::to_string(fma_threads) + " threads, best of " + std::to_string(fma_reps + 1) + " runs";
    L.json = {{"bandwidth_method", "cpu_stream_triad"}, {"array_mib", array_mib}, {"threads", threads},
              {"llc_bytes", llc}, {"peak_method", "cpu_measured_fma"}, {"isa", detail::cpu::to_string(isa)},
              {"fma_lanes", fma_lanes(isa)}, {"fma_chains", fma_chains}};
  }
  L.json["bandwidth_gbs"] = L.bandwidth_gbs;
  L.json["peak_gflops"] = L.peak_gflops;
  L.json["bandwidth_how"] = L.bandwidth_how;
  L.json["peak_how"] = L.peak_how;
  return L;
}

// ---- kernel rows -------------------------------------------------------------------------------

struct KernelRow {
  std::string kernel, size;
  double ms = 0;            // median per call
  double amount = 0;        // bytes or flops of the model, per call
  bool flops = false;       // amount is flops (against the peak), else bytes (against the bandwidth)
  double limit = 0;         // GB/s or GFLOP/s
  StepTiming timing;
  nlohmann::json extra = nlohmann::json::object();

  double rate() const { return amount / (ms * 1e-3) / 1e9; }  // GB/s or GFLOP/s
  double percent() const { return 100.0 * rate() / limit; }
};

struct Runner {
  const Options& o;
  Context& ctx;
  const Limits& limits;
  std::vector<KernelRow> results;
  std::vector<std::string> notes;

  int warmup(int fallback) const { return o.warmup > 0 ? o.warmup : fallback; }
  int steps(int fallback) const { return o.steps > 0 ? o.steps : fallback; }
  void log(const std::string& what) const {
    if (o.verbose) std::fprintf(stderr, "fgn bench kernels: %s\n", what.c_str());
  }
  void add(KernelRow r) {
    r.ms = r.timing.median_ms;
    r.limit = r.flops ? limits.peak_gflops : limits.bandwidth_gbs;
    if (o.verbose)
      std::fprintf(stderr, "fgn bench kernels:   %s, %s: %.4g ms, %.4g %s (%.3g %%)\n", r.kernel.c_str(), r.size.c_str(),
                   r.ms, r.rate(), r.flops ? "GFLOP/s" : "GB/s", r.percent());
    results.push_back(std::move(r));
  }

  // 1. Neighbour search rebuild (binning and the CSR list) on a cubic lattice at 2.1 l0.
  void neighbour_search() {
    constexpr float l0 = 0.05f, radius = 2.1f * l0;
    const std::vector<std::size_t> sizes = o.quick ? std::vector<std::size_t>{4000} : std::vector<std::size_t>{30000, 1000000};
    for (const std::size_t target : sizes) {
      const int side = static_cast<int>(std::lround(std::cbrt(static_cast<double>(target))));
      std::vector<Vec3> host;
      host.reserve(static_cast<std::size_t>(side) * side * side);
      for (int k = 0; k < side; ++k)
        for (int j = 0; j < side; ++j)
          for (int i = 0; i < side; ++i) host.push_back({i * l0, j * l0, k * l0});
      const std::size_t n = host.size();
      log("neighbour search rebuild, " + fmt_count(n) + " points");
      Buffer<Vec3> points = Buffer<Vec3>::from_host(host, ctx.space());
      CellGrid grid(ctx.space(), make_grid({0, 0, 0}, host.back(), radius));
      NeighborList list(ctx.space());
      KernelRow r;
      r.kernel = "neighbour search rebuild (2.1 l0)";
      r.size = fmt_count(n) + " points";
      r.timing = time_steps(ctx, warmup(3), steps(o.quick ? 5 : (n > 100000 ? 20 : 50)), [&] {
        grid.bin_async(ctx, points.view(), 0);
        find_neighbors(ctx, {points.view(), 0}, radius, {&grid}, list);
      });
      const double entries = static_cast<double>(list.num_entries());
      const double cells = static_cast<double>(grid.spec().num_cells());
      // Minimal traffic: binning reads the positions (12 B) and writes a key (4 B); the sort reads and
      // writes keys and indices once (16 B); the cell starts are written (4 B per cell); the list
      // reads the query positions and the binned positions once (24 B) and the cell starts (4 B per
      // cell) and writes the row offsets (4 B) and the entries (4 B each).
      r.amount = static_cast<double>(n) * (12 + 4 + 16 + 24 + 4) + cells * 8 + entries * 4;
      r.extra = {{"points", n}, {"cells", cells}, {"entries", entries}, {"neighbours_per_point", entries / static_cast<double>(n)},
                 {"points_per_s", static_cast<double>(n) / (r.timing.median_ms * 1e-3)}};
      add(std::move(r));
    }
    notes.push_back("Neighbour search: bytes = points × 60 B (positions read for binning 12, key written 4, keys and "
                    "indices read and written by the sort 16, query and binned positions read 24, row offset written 4) "
                    "+ cells × 8 B (starts written and read) + entries × 4 B; the least any rebuild moves, so the "
                    "share of bandwidth is a lower bound of the traffic actually achieved.");
  }

  // Flops of an MLP on one row: 2 · Σ in × out over its layers.
  static double mlp_flops(const nn::MlpLayout& l) {
    double f = 0;
    for (std::size_t k = 0; k + 1 < l.sizes.size(); ++k) f += 2.0 * l.sizes[k] * l.sizes[k + 1];
    return f;
  }

  // 2. MLP throughput: the node networks' inference on a batch of rows without edges (encoder, the
  // update MLPs and the decoder on every row; the weighted mean has nothing to sum).
  void mlp(const nn::FgnModel& model) {
    const std::uint32_t rows = o.quick ? 8192u : (ctx.is_cuda() ? (1u << 20) : (1u << 17));
    for (const nn::NetRole role : {nn::NetRole::advection, nn::NetRole::pressure}) {
      if (!model.has(role)) continue;
      const nn::NetModel& net = model.net(role);
      if (net.config.kind != nn::NetworkConfig::Kind::node) continue;
      log(std::string("MLP throughput, ") + nn::to_string(role) + " net, " + fmt_count(rows) + " rows");
      nn::Network<float> network(net.config, ctx.space());
      const nn::NetworkLayout& layout = network.layout();
      Buffer<float> params = Buffer<float>::from_host(net.parameters, ctx.space());
      std::mt19937 rng(7);
      std::normal_distribution<float> nd(0.f, 1.f);
      std::vector<float> feats(static_cast<std::size_t>(rows) * net.config.inputs);
      for (float& f : feats) f = nd(rng);
      Buffer<float> features = Buffer<float>::from_host(feats, ctx.space());
      const std::vector<std::uint32_t> zeros(rows + 1, 0);
      Buffer<std::uint32_t> offsets = Buffer<std::uint32_t>::from_host(zeros, ctx.space());
      Buffer<std::uint32_t> none = Buffer<std::uint32_t>::from_host(std::vector<std::uint32_t>{0}, ctx.space());
      Buffer<float> weight = Buffer<float>::from_host(std::vector<float>{0.f}, ctx.space());
      nn::GraphBatch<float> b;
      b.graph = {rows, rows, 0, offsets.data(), none.data(), none.data(), offsets.data(), none.data()};
      b.edge_weight = weight.data();
      b.features = {features.data(), rows, static_cast<std::uint32_t>(net.config.inputs)};
      b.output_rows = rows;
      nn::NetworkCache<float> cache(ctx.space());
      nn::Matrix<float> out(ctx.space());
      KernelRow r;
      r.kernel = std::string("MLP throughput, ") + nn::to_string(role) + " net (Network::infer, no edges)";
      r.size = fmt_count(rows) + " rows";
      r.flops = true;
      r.timing = time_steps(ctx, warmup(2), steps(o.quick ? 5 : 20),
                            [&] { network.infer(ctx, params.data(), b, out, cache); });
      double per_row = mlp_flops(layout.encoder) + mlp_flops(layout.decoder);
      for (const auto& u : layout.update) per_row += mlp_flops(u);
      r.amount = per_row * rows;
      r.extra = {{"rows", rows}, {"flops_per_row", per_row}, {"role", nn::to_string(role)}};
      add(std::move(r));
    }
    notes.push_back("MLP throughput: flops = 2 × Σ(in × out) over the layers of the encoder, the update MLPs and "
                    "the decoder, per row (biases and ReLU not counted); the batch is a graph without edges, so "
                    "message passing adds nothing." +
                    std::string(ctx.is_cuda() ? "" : " The CPU dense kernels multiply and add separately (no FMA), "
                                                     "the peak counts FMAs."));
  }

  // 3. Message passing: the advection net on graph 1 of the dam collapse, fused (GPU) and layer by layer.
  void message_passing(const nn::FgnModel& model) {
    if (!model.has(nn::NetRole::advection)) {
      notes.push_back("Message passing: skipped, the model has no advection net.");
      return;
    }
    const nn::NetModel& net = model.net(nn::NetRole::advection);
    const Scene scene = dam_collapse_scene(o.quick ? 500 : 30000, 0);
    const HostParticles initial = build_particles(scene);
    const Aabb domain = scene_domain(scene, initial);
    const float cutoff = net.cutoff_l0 * scene.physics.l0;
    log("message passing, advection net on graph 1 of " + scene.name);
    ParticleSet ps(initial, ctx.space());
    const auto nb = static_cast<std::uint32_t>(ps.boundary_count()), n = static_cast<std::uint32_t>(ps.size());
    GraphBuilder builder(ctx, make_grid(domain.min, domain.max, cutoff));
    builder.set_boundary(ctx, Span<const Vec3>(ps.position.data(), nb));
    NodeGraph g(ctx.space());
    builder.build_advection(ctx, Span<const Vec3>(ps.position.data(), n), nb, cutoff, g);
    ctx.synchronize();
    const std::uint32_t nodes = g.num_nodes, rows = g.num_centres, edges = g.num_edges;
    const std::vector<std::uint32_t> offsets = g.offsets.to_host();
    const double out_edges = offsets.size() > rows ? offsets[rows] : edges;  // edges into the decoded rows

    std::mt19937 rng(11);
    std::normal_distribution<float> nd(0.f, 1.f);
    std::vector<float> feats(static_cast<std::size_t>(nodes) * net.config.inputs);
    for (float& f : feats) f = nd(rng);
    Buffer<float> features = Buffer<float>::from_host(feats, ctx.space());
    Buffer<float> params = Buffer<float>::from_host(net.parameters, ctx.space());
    nn::GraphBatch<float> b;
    b.graph = g.view();
    b.edge_weight = g.weight.data();
    b.features = {features.data(), nodes, static_cast<std::uint32_t>(net.config.inputs)};
    b.output_rows = rows;

    // The work of the minimal evaluation (what the fused kernels do): the encoder on every node, the
    // update MLPs on every node but in the last layer, which with the decoder covers the decoded rows
    // only; per edge and layer a weighted sum over the latent width (2 L flops) and the weight sum.
    const nn::NetworkConfig& c = net.config;
    const nn::NetworkLayout layout = nn::make_layout(c);
    const double L = c.latent;
    double flops = mlp_flops(layout.encoder) * nodes + mlp_flops(layout.decoder) * rows;
    double bytes = 4.0 * nodes * (c.inputs + L) + 4.0 * rows * c.outputs;  // features in, embeddings out; output
    for (int l = 0; l < c.layers; ++l) {
      const bool last = l + 1 == c.layers;
      const double lrows = last ? rows : nodes, ledges = last ? out_edges : edges;
      flops += mlp_flops(layout.update[static_cast<std::size_t>(l)]) * lrows + ledges * (2.0 * L + 1.0);
      // Row offsets, per edge its source and weight, every embedding read once, new embeddings written.
      bytes += 4.0 * (lrows + 1) + 8.0 * ledges + 4.0 * L * nodes + (last ? 0.0 : 4.0 * L * lrows);
    }
    const std::string size = fmt_count(nodes) + " nodes, " + fmt_count(edges) + " edges";
    const nlohmann::json extra = {{"scene", scene.name}, {"nodes", nodes},     {"decoded_rows", rows},
                                  {"edges", edges},      {"flops", flops},     {"bytes", bytes},
                                  {"cutoff_l0", net.cutoff_l0}, {"layers", c.layers}};
    auto add_pair = [&](const std::string& label, const StepTiming& t) {
      for (const bool is_flops : {true, false}) {
        KernelRow r;
        r.kernel = label + (is_flops ? " — flops" : " — bytes");
        r.size = size;
        r.flops = is_flops;
        r.amount = is_flops ? flops : bytes;
        r.timing = t;
        r.extra = extra;
        add(std::move(r));
      }
    };
    const int w = warmup(2), s = steps(o.quick ? 5 : 30);
    if (ctx.is_cuda()) {
      if (nn::fused_inference_supported(c)) {
        Buffer<float> scratch(ctx.space());
        nn::Matrix<float> out(ctx.space());
        const StepTiming t = time_steps(ctx, w, s, [&] {
          nn::fused_node_forward(ctx, c, layout, params.data(), b, out, scratch);
        });
        add_pair("fused message passing, advection net", t);
      } else {
        notes.push_back("Fused message passing: skipped, the model's advection net has a configuration the fused "
                        "kernels do not run (fgn/nn/fused.hpp).");
      }
    } else {
      notes.push_back("Fused message passing: skipped on the CPU (the fused kernels are GPU only); the layer-by-layer "
                      "rows run the same network on the same graph.");
    }
    nn::Network<float> network(c, ctx.space());
    nn::NetworkCache<float> cache(ctx.space());
    nn::Matrix<float> out(ctx.space());
    const StepTiming t = time_steps(ctx, w, s, [&] { network.infer(ctx, params.data(), b, out, cache); });
    add_pair("message passing, advection net, layer by layer (Network::infer)", t);
    notes.push_back("Message passing: the advection net (" + std::to_string(c.layers) + " layers, latent " +
                    std::to_string(c.latent) + ") on graph 1 of " + scene.name + " at " + fmt(net.cutoff_l0) +
                    " l0, random features. Flops and bytes are those of the minimal evaluation, the same for both "
                    "rows: MLP flops (encoder on every node, update MLPs on every node except in the last layer, "
                    "which with the decoder covers the decoded rows only) plus (2 × latent + 1) per edge and layer; "
                    "bytes: features read, embeddings written and read once per layer, row offsets, 8 B (source, "
                    "weight) per edge and layer, outputs written — gathered neighbour embeddings assumed to come "
                    "from cache. The layer-by-layer pass does more than that (it writes every activation and "
                    "updates every node in the last layer), so its shares are of useful work.");
  }

  // 4. CG iterations of the MPS pressure solve on the dam collapse.
  void cg() {
    const Scene scene = dam_collapse_scene(o.quick ? 500 : 30000, 0);
    const HostParticles initial = build_particles(scene);
    log("CG iteration, MPS pressure solve on " + scene.name);
    MpsSolver solver(ctx, scene, initial);
    const int w = warmup(o.quick ? 2 : 5), s = steps(o.quick ? 3 : 20);
    for (int k = 0; k < w; ++k) solver.step();
    solver.enable_timing(true);
    solver.reset_timing();
    double iterations = 0, unknowns = 0;
    std::vector<double> per_iteration;
    const auto t0 = Clock::now();
    for (int k = 0; k < s; ++k) {
      solver.step();
      iterations += solver.last_stats().cg_iterations;
      unknowns += solver.last_stats().unknowns;
    }
    const double wall_ms = ms_since(t0);
    const StageTimer* timer = solver.timer();
    const double solve_ms = timer ? timer->total_ms(mps_pressure_solve) : 0.0;
    solver.enable_timing(false);
    if (iterations <= 0 || solve_ms <= 0) {
      notes.push_back("CG iteration: skipped, the pressure solve took no iterations.");
      return;
    }
    unknowns /= s;
    // Matrix size: rows are all non-dummy particles (rows that are no unknowns are identity rows);
    // off-diagonal entries ≈ unknowns × the mean count of non-dummy neighbours within re_lap, counted
    // on the last state (an upper bound: neighbours above the free surface are not columns).
    const HostParticles last = solver.particles().to_host();
    const std::size_t nd = last.counts().dummy;
    const std::vector<Vec3> solve_x(last.position.begin() + static_cast<std::ptrdiff_t>(nd), last.position.end());
    const float re_lap = scene.solver.mps.re_laplacian * scene.physics.l0;
    Context cpu(Backend::cpu);
    Vec3 lo, hi;
    last.bounds(lo, hi);
    CellGrid grid(MemorySpace::host, make_grid(lo, hi, re_lap));
    grid.bin_async(cpu, Span<const Vec3>(solve_x.data(), solve_x.size()), 0);
    NeighborList list(MemorySpace::host);
    find_neighbors(cpu, {Span<const Vec3>(solve_x.data(), solve_x.size()), 0}, re_lap, {&grid}, list);
    const double rows = static_cast<double>(solve_x.size());
    const double mean_neighbours = static_cast<double>(list.num_entries()) / std::max(rows, 1.0);
    const double nnz = unknowns * mean_neighbours;
    KernelRow r;
    r.kernel = "CG iteration (MPS pressure solve)";
    r.size = fmt_count(static_cast<std::size_t>(rows)) + " rows, ≈" + fmt_count(static_cast<std::size_t>(nnz)) + " non-zeros";
    r.timing.steps = static_cast<int>(iterations);
    r.timing.median_ms = r.timing.mean_ms = r.timing.event_mean_ms = solve_ms / iterations;
    // Per iteration: the product reads each entry's value and column (8 B), per row its start, length
    // and diagonal (16 B), the input vector once and the output (16 B); the fused update pass reads 11
    // and writes 9 vectors of doubles (160 B per row).
    r.amount = nnz * 8.0 + rows * (16.0 + 16.0 + 160.0);
    r.extra = {{"scene", scene.name},
               {"steps", s},
               {"cg_iterations_per_step", iterations / s},
               {"unknowns", unknowns},
               {"rows", rows},
               {"mean_neighbours_re_lap", mean_neighbours},
               {"nnz_estimate", nnz},
               {"pressure_solve_ms_per_step", solve_ms / s},
               {"step_ms", wall_ms / s}};
    add(std::move(r));
    notes.push_back("CG iteration: pressure-solve stage time over the CG iterations of " + std::to_string(s) +
                    " steps of " + scene.name + " (" + fmt(iterations / s) + " iterations per step, " +
                    fmt_count(static_cast<std::size_t>(unknowns)) + " unknowns); it includes the solve's setup, "
                    "the convergence checks every few iterations and the final residual. Bytes per iteration = "
                    "non-zeros × 8 B (float value, column) + rows × 192 B (row start, length and diagonal 16, the "
                    "product's input and output vectors 16, the fused update of the Chronopoulos–Gear recurrence: "
                    "11 vectors of doubles read, 9 written, 160), gathered vector entries assumed from cache; "
                    "non-zeros ≈ unknowns × " + fmt(mean_neighbours) + " (mean non-dummy neighbours within re_lap = " +
                    fmt(scene.solver.mps.re_laplacian) + " l0 on the last state; an upper bound).");
  }
};

}  // namespace

SuiteResult run_kernels(const Options& o) {
  Context ctx(o.backend);
  const std::string device = device_description(o.backend);
  if (o.verbose) std::fprintf(stderr, "fgn bench kernels: machine limits on %s\n", device.c_str());
  const Limits limits = measure_limits(ctx, o);
  if (o.verbose)
    std::fprintf(stderr, "fgn bench kernels:   bandwidth %.4g GB/s, FP32 peak %.4g GFLOP/s\n", limits.bandwidth_gbs,
                 limits.peak_gflops);

  std::string model_desc;
  const nn::FgnModel model = benchmark_model(o, 0.05f, 0.002f, &model_desc);
  Runner run{o, ctx, limits, {}, {}};
  run.neighbour_search();
  run.mlp(model);
  run.message_passing(model);
  run.cg();

  SuiteResult r;
  r.name = "kernels";
  Table lim;
  lim.title = "Machine limits (" + std::string(to_string(o.backend)) + ")";
  lim.header = {"limit", "value", "how obtained"};
  lim.rows.push_back({"memory bandwidth", fmt(limits.bandwidth_gbs) + " GB/s", limits.bandwidth_how});
  lim.rows.push_back({"FP32 arithmetic peak", fmt(limits.peak_gflops) + " GFLOP/s", limits.peak_how});
  lim.notes = "Device: " + device + ". GB = 10⁹ bytes.";
  r.tables.push_back(lim);

  Table k;
  k.title = "Kernels against the limits (" + std::string(to_string(o.backend)) + ")";
  k.header = {"kernel", "size", "time [ms]", "achieved", "limit", "% of limit"};
  r.data["device"] = device;
  r.data["backend"] = to_string(o.backend);
  r.data["quick"] = o.quick;
  r.data["model"] = model_desc;
  r.data["limits"] = limits.json;
  r.data["rows"] = nlohmann::json::array();
  for (const KernelRow& row : run.results) {
    const char* unit = row.flops ? " GFLOP/s" : " GB/s";
    k.rows.push_back({row.kernel, row.size, fmt(row.ms), fmt(row.rate()) + unit, fmt(row.limit) + unit,
                      fmt(row.percent(), 2) + " %"});
    nlohmann::json j = {{"kernel", row.kernel},
                        {"size", row.size},
                        {"ms", row.ms},
                        {"metric", row.flops ? "flops" : "bytes"},
                        {"amount", row.amount},
                        {"rate", row.rate()},
                        {"unit", row.flops ? "GFLOP/s" : "GB/s"},
                        {"limit", row.limit},
                        {"percent", row.percent()},
                        {"timing", row.timing.json()},
                        {"details", row.extra}};
    r.data["rows"].push_back(j);
  }
  k.notes = "Times: median of the timed calls (host clock, each call ended by a stream synchronisation); CG: stage "
            "time per iteration. Model: " + model_desc + ".";
  for (const std::string& n : run.notes) k.notes += "\n\n" + n;
  r.data["notes"] = run.notes;
  r.tables.push_back(k);
  return r;
}

}  // namespace fgn::bench
