// Neighbour search per step on a cubic lattice at radius 2.1 l0: binning (cell keys, sort by
// counting or by radix sort, cell starts) and the CSR list (on the GPU in one pass, or in three: count, scan, fill; large query sets
// always in three, a thread per query: detail::thread_walk_min_queries; the WarpWalk and ThreadWalk
// rows fix the walk at every size). Each timed
// iteration ends with the list complete on the device (find_neighbors synchronises), so wall-clock
// time is the cost a solver step pays.
//   fgn_bench_neighbor_search --benchmark_filter=... --benchmark_out=result.json
#include <benchmark/benchmark.h>

#include <chrono>

#include "bench_util.hpp"
#include "fgn/context.hpp"
#include "fgn/neighbor_search.hpp"

namespace fgn::bench {
namespace {

constexpr float l0 = 0.05f;
constexpr float radius = 2.1f * l0;

struct Setup {
  Context ctx;
  Buffer<Vec3> points;
  CellGrid grid;
  NeighborList list;
  std::size_t n;

  Setup(Backend b, std::size_t target)
      : ctx(b), points(ctx.space()), grid(ctx.space()), list(ctx.space()) {
    const auto host = cubic_lattice(target, l0);
    n = host.size();
    points = Buffer<Vec3>::from_host(host, ctx.space());
    Vec3 hi = host.back();
    grid.set_spec(make_grid({0, 0, 0}, hi, radius));
  }
};

template <class F>
void timed_loop(benchmark::State& state, Context& ctx, F&& f) {
  for (int i = 0; i < 3; ++i) f();  // warm-up: allocations grow to their final size
  ctx.synchronize();
  for (auto _ : state) {
    const auto t0 = std::chrono::steady_clock::now();
    f();
    ctx.synchronize();
    const auto t1 = std::chrono::steady_clock::now();
    state.SetIterationTime(std::chrono::duration<double>(t1 - t0).count());
  }
}

using Sort = CellGrid::GpuSort;

using Walk = NeighborList::GpuWalk;

void run(benchmark::State& state, Backend backend, int what, bool single_pass = true, Sort sort = Sort::counting,
         Walk walk = Walk::by_size) {
  if (!backend_usable(backend)) {
    state.SkipWithError("no usable CUDA GPU");
    return;
  }
  Setup s(backend, static_cast<std::size_t>(state.range(0)));
  s.list.set_single_pass(single_pass);
  s.list.set_gpu_walk(walk);
  s.grid.set_gpu_sort(sort);
  auto bin = [&] { s.grid.bin_async(s.ctx, s.points.view(), 0); };
  auto list = [&] { find_neighbors(s.ctx, {s.points.view(), 0}, radius, {&s.grid}, s.list); };
  if (what == 0) {
    timed_loop(state, s.ctx, [&] {
      bin();
      list();
    });
  } else if (what == 1) {
    timed_loop(state, s.ctx, bin);
  } else {
    bin();
    timed_loop(state, s.ctx, list);
  }
  state.counters["particles"] = static_cast<double>(s.n);
  state.counters["neighbours_per_particle"] = static_cast<double>(s.list.num_entries()) / static_cast<double>(s.n);
  state.counters["particles_per_s"] =
      benchmark::Counter(static_cast<double>(s.n), benchmark::Counter::kIsIterationInvariantRate);
  state.counters["memory_MiB"] =
      static_cast<double>(s.grid.memory_bytes() + s.list.memory_bytes() + s.points.bytes()) / (1024.0 * 1024.0);
}

// The rebuild captured once as a CUDA graph and replayed each step (positions change, sizes do not).
void rebuild_graph(benchmark::State& state, bool single_pass, Sort sort = Sort::counting) {
  if (!backend_usable(Backend::cuda)) {
    state.SkipWithError("no usable CUDA GPU");
    return;
  }
  Setup s(Backend::cuda, static_cast<std::size_t>(state.range(0)));
  s.list.set_single_pass(single_pass);
  s.grid.set_gpu_sort(sort);
  auto enqueue = [&] {
    s.grid.bin_async(s.ctx, s.points.view(), 0);
    find_neighbors_async(s.ctx, {s.points.view(), 0}, radius, {&s.grid}, s.list);
  };
  timed_loop(state, s.ctx, [&] {
    s.ctx.run_graph(1, enqueue);
    resolve(s.ctx, s.list);
  });
  state.counters["particles"] = static_cast<double>(s.n);
  state.counters["neighbours_per_particle"] = static_cast<double>(s.list.num_entries()) / static_cast<double>(s.n);
  state.counters["particles_per_s"] =
      benchmark::Counter(static_cast<double>(s.n), benchmark::Counter::kIsIterationInvariantRate);
}

// The GPU list is built in one pass (the default) or, for comparison, in three (ThreePass); the
// points are sorted by cell by counting (the default) or, for comparison, by radix sort (Radix).
void BM_RebuildCudaGraph(benchmark::State& s) { rebuild_graph(s, true); }
void BM_RebuildCudaGraphRadix(benchmark::State& s) { rebuild_graph(s, true, Sort::radix); }
void BM_RebuildCudaGraphThreePass(benchmark::State& s) { rebuild_graph(s, false); }
void BM_RebuildCpu(benchmark::State& s) { run(s, Backend::cpu, 0); }
void BM_RebuildCuda(benchmark::State& s) { run(s, Backend::cuda, 0); }
void BM_RebuildCudaThreePass(benchmark::State& s) { run(s, Backend::cuda, 0, false); }
void BM_BinCpu(benchmark::State& s) { run(s, Backend::cpu, 1); }
void BM_BinCuda(benchmark::State& s) { run(s, Backend::cuda, 1); }
void BM_BinCudaRadix(benchmark::State& s) { run(s, Backend::cuda, 1, true, Sort::radix); }
void BM_ListCpu(benchmark::State& s) { run(s, Backend::cpu, 2); }
void BM_ListCuda(benchmark::State& s) { run(s, Backend::cuda, 2); }
void BM_ListCudaThreePass(benchmark::State& s) { run(s, Backend::cuda, 2, false); }
// The two walks fixed, in three passes (where the thread walk always builds), across their crossover.
void BM_ListCudaWarpWalk(benchmark::State& s) { run(s, Backend::cuda, 2, false, Sort::counting, Walk::warp); }
void BM_ListCudaThreadWalk(benchmark::State& s) { run(s, Backend::cuda, 2, false, Sort::counting, Walk::thread); }

// Sizes: 30k (31³), 1M (100³), 10M (215³). The CPU runs stop at 1M by default (10M takes seconds).
// 250,047 and 262,144 points straddle detail::thread_walk_min_queries: a warp per query below, a
// thread per query from it on (in three passes either way there).
#define FGN_SIZES_GPU ->Arg(30000)->Arg(100000)->Arg(250000)->Arg(262144)->Arg(1000000)->Arg(10000000)
#define FGN_SIZES_CPU ->Arg(30000)->Arg(1000000)
BENCHMARK(BM_RebuildCuda) FGN_SIZES_GPU->UseManualTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_RebuildCudaThreePass) FGN_SIZES_GPU->UseManualTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_RebuildCudaGraph) FGN_SIZES_GPU->UseManualTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_RebuildCudaGraphThreePass) FGN_SIZES_GPU->UseManualTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_RebuildCudaGraphRadix) FGN_SIZES_GPU->UseManualTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_BinCuda) FGN_SIZES_GPU->UseManualTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_BinCudaRadix) FGN_SIZES_GPU->UseManualTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_ListCuda) FGN_SIZES_GPU->UseManualTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_ListCudaThreePass) FGN_SIZES_GPU->UseManualTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_ListCudaWarpWalk)
    ->Arg(30000)->Arg(100000)->Arg(150000)->Arg(200000)->Arg(262144)->Arg(500000)->Arg(1000000)
    ->UseManualTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_ListCudaThreadWalk)
    ->Arg(30000)->Arg(100000)->Arg(150000)->Arg(200000)->Arg(262144)->Arg(500000)->Arg(1000000)
    ->UseManualTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_RebuildCpu) FGN_SIZES_CPU->UseManualTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_BinCpu) FGN_SIZES_CPU->UseManualTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_ListCpu) FGN_SIZES_CPU->UseManualTime()->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace fgn::bench

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  fgn::bench::describe_machine();
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
