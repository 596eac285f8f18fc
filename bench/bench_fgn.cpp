// FGN time per step on the dam-collapse scenes, with the per-stage breakdown (paper Table 5: graph
// building against each network). The networks' cost does not depend on their weights, so without
// --model a model with the paper's architecture and freshly initialised weights is used (its outputs
// scaled down so the flow stays physical for the run).
//   fgn_bench_fgn [--backend cuda|cpu] [--model M.h5] [--scenes a.json,b.json] [--steps N] [--warmup N] [--json out.json]
//                 [--fused]   (GPU: also time each scene with the fused inference kernels)
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <sstream>
#include <string>
#include <vector>

#include "atomic_file.hpp"
#include "fgn/backend.hpp"
#include "fgn/context.hpp"
#include "fgn/detail/runtime.hpp"
#include "fgn/fgn_solver.hpp"
#include "fgn/nn/model.hpp"
#include "fgn/scene.hpp"

#include "bench_util.hpp"

namespace {

fgn::nn::FgnModel untrained_model(float l0, float dt) {
  fgn::nn::FgnModel m;
  m.l0 = l0;
  m.dt = dt;
  std::uint64_t seed = 1;
  for (fgn::nn::NetRole r : {fgn::nn::NetRole::advection, fgn::nn::NetRole::collision, fgn::nn::NetRole::pressure}) {
    fgn::nn::NetModel net = fgn::nn::new_net(r, fgn::nn::default_config(r), fgn::nn::default_cutoff(r), seed++);
    for (float& s : net.output_std) s = r == fgn::nn::NetRole::pressure ? 100.f : 1e-3f;
    m.slot(r) = net;
  }
  return m;
}

int run(int argc, char** argv) {
  std::string backend_name = "auto", json_path, model_path;
  std::string scenes_arg = std::string(FGN_SOURCE_DIR) + "/scenes/dam_collapse_4k.json," + FGN_SOURCE_DIR +
                           "/scenes/dam_collapse_30k.json";
  int steps = 100, warmup = 10;
  bool with_fused = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "missing value after %s\n", a.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--backend") backend_name = next();
    else if (a == "--scenes") scenes_arg = next();
    else if (a == "--model") model_path = next();
    else if (a == "--steps") steps = fgn::bench::parse_count(a, next(), 1);
    else if (a == "--warmup") warmup = fgn::bench::parse_count(a, next(), 0);
    else if (a == "--json") json_path = next();
    else if (a == "--fused") with_fused = true;
    else {
      std::fprintf(stderr, "usage: %s [--backend auto|cpu|cuda] [--model M.h5] [--scenes a.json,b.json] [--steps N] [--warmup N] [--json out.json] [--fused]\n", argv[0]);
      return 2;
    }
  }
  if (!fgn::bench::benchmark_build()) return 2;
  fgn::bench::check_report_path(json_path);
  const fgn::Backend backend = fgn::resolve_backend(backend_name);
  std::printf("device: %s\n", fgn::device_description(backend).c_str());
  const auto names = fgn::fgn_stage_names();
  // The JSON report is written whole at the end (a failed run leaves none).
  const bool want_json = !json_path.empty();
  std::ostringstream json;
  if (want_json) json << "{\"device\": \"" << fgn::device_description(backend) << "\", \"rows\": [\n";
  std::printf("\n| scene | fluid / all | backend | ms/step (median) | close pairs | pressure nodes |");
  for (const auto& n : names) std::printf(" %s |", n.c_str());
  std::printf(" GPU MiB |\n|---|---|---|---|---|---|");
  for (std::size_t k = 0; k < names.size(); ++k) std::printf("---|");
  std::printf("---|\n");
  bool first_row = true;
  for (const std::string& path : fgn::bench::split_list(scenes_arg)) {
   for (const bool fused : {false, true}) {
    if (fused && !(with_fused && backend == fgn::Backend::cuda)) continue;
    const fgn::Scene scene = fgn::load_scene(path);
    const fgn::HostParticles initial = fgn::build_particles(scene);
    const fgn::nn::FgnModel model =
        model_path.empty() ? untrained_model(scene.physics.l0, scene.physics.dt) : fgn::nn::load_model(model_path);
    double median_ms = 0, pairs = 0, nodes = 0, mib = 0;
    std::vector<double> stage;
    for (int pass = 0; pass < 2; ++pass) {
      fgn::Context ctx(backend);
      const fgn::detail::AllocationPeak held(fgn::MemorySpace::device);  // the solver's device buffers at most
      fgn::FgnSolver solver(ctx, scene, initial, model, model_path.empty() ? "(untrained)" : model_path);
      solver.set_fused_inference(fused);
      solver.enable_timing(pass == 1);
      std::vector<double> ms;
      for (int s = 0; s < warmup + steps; ++s) {
        const auto t0 = std::chrono::steady_clock::now();
        solver.step();
        const auto t1 = std::chrono::steady_clock::now();
        if (s + 1 == warmup) solver.reset_timing();
        if (s >= warmup && pass == 0) {
          ms.push_back(std::chrono::duration<double, std::milli>(t1 - t0).count());
          pairs += solver.last_stats().collision_pairs;
          nodes += solver.last_stats().pressure_nodes;
        }
      }
      if (pass == 0) {
        std::sort(ms.begin(), ms.end());
        median_ms = ms[ms.size() / 2];
        pairs /= steps;
        nodes /= steps;
        mib = held.mib();
      } else {
        const fgn::StageTimer* t = solver.timer();
        for (int k = 0; k < t->num_stages(); ++k) stage.push_back(t->total_ms(k) / static_cast<double>(t->steps()));
      }
    }
    std::printf("| %s | %zu / %zu | %s | %.3f | %.0f | %.0f |", scene.name.c_str(), initial.counts().fluid,
                initial.size(), fused ? "cuda (fused)" : fgn::to_string(backend), median_ms, pairs, nodes);
    for (double s : stage) std::printf(" %.3f |", s);
    std::printf(" %.0f |\n", mib);
    std::fflush(stdout);
    if (want_json) {
      json << (first_row ? "" : ",\n") << "  {\"scene\": \"" << scene.name << "\", \"fluid\": " << initial.counts().fluid
           << ", \"total\": " << initial.size() << ", \"median_ms\": " << median_ms << ", \"close_pairs\": " << pairs
           << ", \"pressure_nodes\": " << nodes << ", \"gpu_mib\": " << mib << ", \"fused\": " << (fused ? "true" : "false")
           << ", \"stages_ms\": {";
      for (std::size_t k = 0; k < stage.size(); ++k) json << (k ? ", " : "") << "\"" << names[k] << "\": " << stage[k];
      json << "}}";
    }
    first_row = false;
   }
  }
  if (want_json) {
    json << "\n]}\n";
    fgn::write_file_atomically(json_path, json.str());
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  return fgn::bench::run_guarded("fgn_bench_fgn", [&] { return run(argc, argv); });
}
