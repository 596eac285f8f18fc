// Suite "breakdown" (paper Table 5): where the time of one FGN step and one MPS step goes, stage by
// stage, on the 30k-fluid dam collapse with all its wall and dummy particles.
#include <cstdio>
#include <numeric>

#include "fgn/build_info.hpp"
#include "fgn/fgn_solver.hpp"
#include "fgn/mps.hpp"
#include "harness/harness.hpp"

namespace fgn::bench {
namespace {

struct Variant {
  std::string label;
  StepTiming timing;
  double cg_iterations = 0;  // MPS: mean over the timed steps
};

Scene breakdown_scene(const Options& o) {
  if (o.quick) return dam_collapse_scene(500, 0);
  return load_scene(std::string(source_dir()) + "/scenes/dam_collapse_30k.json");
}

}  // namespace

SuiteResult run_breakdown(const Options& o) {
  const int warmup = o.warmup > 0 ? o.warmup : (o.quick ? 2 : 10);
  const int steps = o.steps > 0 ? o.steps : (o.quick ? 5 : 100);
  const int stage_steps = o.quick ? 3 : std::max(10, steps / 2);
  const Scene scene = breakdown_scene(o);
  const HostParticles initial = build_particles(scene);
  std::string model_desc;
  const nn::FgnModel model = benchmark_model(o, scene.physics.l0, scene.physics.dt, &model_desc);
  Context ctx(o.backend);
  std::vector<Variant> fgn, mps;

  auto log = [&](const std::string& what) {
    if (o.verbose) std::fprintf(stderr, "fgn bench breakdown: %s on %s\n", what.c_str(), scene.name.c_str());
  };
  for (const bool fused : {false, true}) {
    if (fused && !ctx.is_cuda()) continue;
    log(fused ? "FGN (fused inference)" : "FGN");
    const detail::AllocationPeak memory(MemorySpace::device);  // the solver's device buffers at most
    FgnSolver solver(ctx, scene, initial, model, model_desc);
    solver.set_fused_inference(fused);
    Variant v{fused ? "FGN, fused inference" : "FGN", {}, 0};
    v.timing = time_solver(ctx, solver, warmup, steps, stage_steps);
    v.timing.device_mib = memory.mib();
    fgn.push_back(v);
  }
  struct MpsSetting {
    const char* label;
    double tol;
    bool relative;
    int cap;
  };
  for (const MpsSetting& s : {MpsSetting{"MPS, CG rtol 1e-5 ≤ 100 it (training labels)", 1e-5, true, 100},
                              MpsSetting{"MPS, CG atol 0.1 ≤ 10 it (paper's benchmark)", 0.1, false, 10}}) {
    log(s.label);
    Scene sc = scene;
    sc.solver.mps.cg_tolerance = s.tol;
    sc.solver.mps.cg_relative = s.relative;
    sc.solver.mps.cg_max_iterations = s.cap;
    const detail::AllocationPeak memory(MemorySpace::device);  // the solver's device buffers at most
    MpsSolver solver(ctx, sc, initial);
    double iterations = 0;
    Variant v{s.label, {}, 0};
    v.timing = time_solver(ctx, solver, warmup, steps, stage_steps,
                           [&] { iterations += solver.last_stats().cg_iterations; });
    v.timing.device_mib = memory.mib();
    v.cg_iterations = iterations / steps;
    mps.push_back(v);
  }

  SuiteResult r;
  r.name = "breakdown";
  const std::string counts = fmt_count(initial.counts().fluid) + " fluid / " + fmt_count(initial.size()) + " particles";
  auto stage_table = [&](const std::string& title, const std::vector<Variant>& vs) {
    Table t;
    t.title = title;
    t.header = {"stage"};
    for (const auto& v : vs) {
      t.header.push_back(v.label + " [ms]");
      t.header.push_back("share");
    }
    const auto& names = vs.front().timing.stage_names;
    for (std::size_t k = 0; k < names.size(); ++k) {
      std::vector<std::string> row{names[k]};
      for (const auto& v : vs) {
        const double sum = std::accumulate(v.timing.stage_ms.begin(), v.timing.stage_ms.end(), 0.0);
        row.push_back(fmt(v.timing.stage_ms[k]));
        row.push_back(sum > 0 ? fmt(100.0 * v.timing.stage_ms[k] / sum, 2) + " %" : "—");
      }
      t.rows.push_back(row);
    }
    std::vector<std::string> total{"sum of stages"};
    for (const auto& v : vs) {
      total.push_back(fmt(std::accumulate(v.timing.stage_ms.begin(), v.timing.stage_ms.end(), 0.0)));
      total.push_back("100 %");
    }
    t.rows.push_back(total);
    return t;
  };
  Table fgn_t = stage_table("FGN step by stage, " + scene.name + " (" + counts + ")", fgn);
  // The paper's grouping: graph building against the networks' calculation.
  for (const auto& v : fgn) {
    const auto& st = v.timing.stage_ms;
    const double graphs = st[fgn_graph1] + st[fgn_graph2];
    const double nets = st[fgn_advection] + st[fgn_collision] + st[fgn_pressure];
    const double rest = std::accumulate(st.begin(), st.end(), 0.0) - graphs - nets;
    fgn_t.notes += v.label + ": neighbour search (graphs 1 and 2) " + fmt(graphs) + " ms, networks " + fmt(nets) +
                   " ms, other (density, gradient, update) " + fmt(rest) + " ms. ";
  }
  fgn_t.notes += "Model: " + model_desc + ". Paper (GTX 1080 Ti): 141.8 ms, of which neighbour search 125.5 ms.";
  r.tables.push_back(fgn_t);
  Table mps_t = stage_table("MPS step by stage, " + scene.name + " (" + counts + ")", mps);
  mps_t.notes = "Paper (GTX 1080 Ti): about 900 ms per step, its CG 580.4 ms.";
  r.tables.push_back(mps_t);

  Table sum;
  sum.title = "Whole step, " + scene.name;
  sum.header = {"solver", "ms/step (median)", "mean (device events)", "min", "CG iterations", "device MiB",
                "MPS (training) / this"};
  const double ref = mps.front().timing.median_ms;
  for (const auto* group : {&fgn, &mps})
    for (const auto& v : *group)
      sum.rows.push_back({v.label, fmt(v.timing.median_ms), fmt(v.timing.event_mean_ms), fmt(v.timing.min_ms),
                          v.cg_iterations > 0 ? fmt(v.cg_iterations) : "", ctx.is_cuda() ? fmt(v.timing.device_mib) : "—",
                          fmt(ref / v.timing.median_ms) + "×"});
  sum.notes = std::to_string(warmup) + " warm-up and " + std::to_string(steps) +
              " timed steps per row; stage times from " + std::to_string(stage_steps) +
              " further steps with the stage timer on. The authors' code on an H100: FGN 96.0 ms, MPS 550.3 ms.";
  r.tables.insert(r.tables.begin(), sum);

  r.data["scene"] = scene.name;
  r.data["fluid"] = initial.counts().fluid;
  r.data["particles"] = initial.size();
  r.data["model"] = model_desc;
  r.data["rows"] = nlohmann::json::array();
  for (const auto* group : {&fgn, &mps})
    for (const auto& v : *group) {
      nlohmann::json j = v.timing.json();
      j["solver"] = v.label;
      if (v.cg_iterations > 0) j["cg_iterations"] = v.cg_iterations;
      r.data["rows"].push_back(j);
    }
  return r;
}

}  // namespace fgn::bench
