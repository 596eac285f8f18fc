// MPS time per step on the dam-collapse scenes, with the per-stage breakdown (paper Table 5) and the CG
// iterations, at the paper's training setting (relative tolerance 1e-5, at most 100 iterations) and its
// benchmark setting (absolute tolerance 0.1, at most 10 iterations).
//   fgn_bench_mps [--backend cuda|cpu] [--scenes a.json,b.json] [--steps N] [--warmup N] [--json out.json]
// Each step is timed with the host clock around MpsSolver::step(), which returns with the step done on
// the device; stage times come from events recorded between the stages (run separately, so that the
// totals carry no timing overhead).
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <sstream>
#include <string>
#include <vector>

#include "atomic_file.hpp"
#include "fgn/backend.hpp"
#include "fgn/context.hpp"
#include "fgn/detail/runtime.hpp"
#include "fgn/mps.hpp"
#include "fgn/scene.hpp"

#include "bench_util.hpp"

namespace {

struct Setting {
  const char* name;
  double tolerance;
  bool relative;
  int max_iterations;
};

struct Row {
  std::string scene, setting, backend;
  std::size_t fluid = 0, total = 0;
  double median_ms = 0, mean_ms = 0, cg_iterations = 0, ms_per_cg_iteration = 0, memory_mib = 0;
  std::vector<double> stage_ms;
};

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0.0 : v[v.size() / 2];
}

int run(int argc, char** argv) {
  std::string backend_name = "auto", json_path;
  std::string scenes_arg = std::string(FGN_SOURCE_DIR) + "/scenes/dam_collapse_4k.json," + FGN_SOURCE_DIR +
                           "/scenes/dam_collapse_30k.json";
  int steps = 100, warmup = 10;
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
    else if (a == "--steps") steps = fgn::bench::parse_count(a, next(), 1);
    else if (a == "--warmup") warmup = fgn::bench::parse_count(a, next(), 0);
    else if (a == "--json") json_path = next();
    else {
      std::fprintf(stderr, "usage: %s [--backend auto|cpu|cuda] [--scenes a.json,b.json] [--steps N] [--warmup N] [--json out.json]\n", argv[0]);
      return 2;
    }
  }
  if (!fgn::bench::benchmark_build()) return 2;
  fgn::bench::check_report_path(json_path);
  const fgn::Backend backend = fgn::resolve_backend(backend_name);
  std::printf("device: %s\n", fgn::device_description(backend).c_str());
  const Setting settings[] = {{"train (rtol 1e-5, <=100 it)", 1e-5, true, 100},
                              {"bench (atol 0.1, <=10 it)", 0.1, false, 10}};
  const auto stage_names = fgn::mps_stage_names();
  std::vector<Row> rows;
  for (const std::string& path : fgn::bench::split_list(scenes_arg)) {
    const fgn::Scene base = fgn::load_scene(path);
    const fgn::HostParticles initial = fgn::build_particles(base);
    for (const Setting& st : settings) {
      fgn::Scene scene = base;
      scene.solver.mps.cg_tolerance = st.tolerance;
      scene.solver.mps.cg_relative = st.relative;
      scene.solver.mps.cg_max_iterations = st.max_iterations;
      Row row;
      row.scene = scene.name;
      row.setting = st.name;
      row.backend = fgn::to_string(backend);
      row.fluid = initial.counts().fluid;
      row.total = initial.size();
      for (int pass = 0; pass < 2; ++pass) {  // pass 0: totals; pass 1: per-stage breakdown
        fgn::Context ctx(backend);
        const fgn::detail::AllocationPeak held(fgn::MemorySpace::device);  // the solver's device buffers at most
        fgn::MpsSolver solver(ctx, scene, initial);
        solver.enable_timing(pass == 1);
        std::vector<double> ms;
        double iterations = 0;
        for (int s = 0; s < warmup + steps; ++s) {
          const auto t0 = std::chrono::steady_clock::now();
          solver.step();
          const auto t1 = std::chrono::steady_clock::now();
          if (s + 1 == warmup) solver.reset_timing();
          if (s >= warmup) {
            ms.push_back(std::chrono::duration<double, std::milli>(t1 - t0).count());
            iterations += solver.last_stats().cg_iterations;
          }
        }
        if (pass == 0) {
          row.median_ms = median(ms);
          double sum = 0;
          for (double m : ms) sum += m;
          row.mean_ms = sum / static_cast<double>(ms.size());
          row.cg_iterations = iterations / steps;
          row.memory_mib = held.mib();
        } else {
          const fgn::StageTimer* t = solver.timer();
          for (int k = 0; k < t->num_stages(); ++k) row.stage_ms.push_back(t->total_ms(k) / static_cast<double>(t->steps()));
          row.ms_per_cg_iteration = row.cg_iterations > 0 ? row.stage_ms[fgn::mps_pressure_solve] / row.cg_iterations : 0;
        }
      }
      rows.push_back(row);
      std::printf("%s | %s | %s: %.3f ms/step (median), %.1f CG iterations\n", row.scene.c_str(), row.setting.c_str(),
                  row.backend.c_str(), row.median_ms, row.cg_iterations);
      std::fflush(stdout);
    }
  }

  std::printf("\n| scene | fluid / all | setting | backend | ms/step (median) | mean | CG it. | ms/CG it. |");
  for (const auto& n : stage_names) std::printf(" %s |", n.c_str());
  std::printf(" GPU MiB |\n|---|---|---|---|---|---|---|---|");
  for (std::size_t k = 0; k < stage_names.size(); ++k) std::printf("---|");
  std::printf("---|\n");
  for (const Row& r : rows) {
    std::printf("| %s | %zu / %zu | %s | %s | %.3f | %.3f | %.1f | %.4f |", r.scene.c_str(), r.fluid, r.total,
                r.setting.c_str(), r.backend.c_str(), r.median_ms, r.mean_ms, r.cg_iterations, r.ms_per_cg_iteration);
    for (double s : r.stage_ms) std::printf(" %.3f |", s);
    std::printf(" %.0f |\n", r.memory_mib);
  }
  if (!json_path.empty()) {
    std::ostringstream out;
    out << "{\"device\": \"" << fgn::device_description(backend) << "\", \"rows\": [\n";
    for (std::size_t i = 0; i < rows.size(); ++i) {
      const Row& r = rows[i];
      out << "  {\"scene\": \"" << r.scene << "\", \"setting\": \"" << r.setting << "\", \"backend\": \"" << r.backend
          << "\", \"fluid\": " << r.fluid << ", \"total\": " << r.total << ", \"median_ms\": " << r.median_ms
          << ", \"mean_ms\": " << r.mean_ms << ", \"cg_iterations\": " << r.cg_iterations
          << ", \"ms_per_cg_iteration\": " << r.ms_per_cg_iteration << ", \"gpu_mib\": " << r.memory_mib
          << ", \"stages_ms\": {";
      for (std::size_t k = 0; k < r.stage_ms.size(); ++k)
        out << (k ? ", " : "") << "\"" << stage_names[k] << "\": " << r.stage_ms[k];
      out << "}}" << (i + 1 < rows.size() ? "," : "") << "\n";
    }
    out << "]}\n";
    fgn::write_file_atomically(json_path, out.str());
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  return fgn::bench::run_guarded("fgn_bench_mps", [&] { return run(argc, argv); });
}
