// Suite "scaling" (paper Fig. 10): ms per step of FGN and MPS against the number of fluid particles,
// dam collapses from 4k to 1M fluid particles and beyond, several random placements of the column per
// size, with the FGN/MPS ratio, particles per second and memory per particle.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>

#include "fgn/error.hpp"
#include "fgn/memory_estimate.hpp"
#include "fgn/fgn_solver.hpp"
#include "fgn/mps.hpp"
#include "fgn/plot.hpp"
#include "harness/harness.hpp"

namespace fgn::bench {
namespace {

enum Col { col_fgn = 0, col_fgn_fused, col_mps, col_mps_paper, col_count };
const char* const kColName[col_count] = {"FGN", "FGN fused", "MPS rtol 1e-5", "MPS atol 0.1, 10 it"};

struct SizeRow {
  std::size_t fluid = 0, particles = 0;
  int placements = 0;
  // Per column: median over placements of the per-placement median ms/step; min and max over placements.
  double ms[col_count] = {}, ms_lo[col_count] = {}, ms_hi[col_count] = {}, mib[col_count] = {};
  bool ran[col_count] = {};
  double cg_iterations = 0;  // MPS rtol: mean
};

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0.0 : v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
}

}  // namespace

SuiteResult run_scaling(const Options& o) {
  Context ctx(o.backend);
  const bool gpu = ctx.is_cuda();
  std::vector<std::size_t> sizes;
  if (o.quick) sizes = {300, 1000};
  else if (gpu) sizes = {4000, 30000, 200000, 1000000, 2000000, 4000000, 8000000, 16000000, 32000000};
  else sizes = {4000, 30000, 200000, 1000000};
  if (o.max_fluid > 0)
    sizes.erase(std::remove_if(sizes.begin(), sizes.end(), [&](std::size_t n) { return n > o.max_fluid; }), sizes.end());
  const int placements = o.placements > 0 ? o.placements : (o.quick ? 2 : 5);
  // Wall-clock budget of the whole suite: a size whose predicted cost does not fit is left out.
  const double budget_s = o.quick ? 60.0 : gpu ? 240.0 : 600.0;
  double total_mib = 0;
  if (gpu) {
    std::size_t free_bytes = 0, total = 0;
    detail::cuda::memory_info(free_bytes, total);
    total_mib = static_cast<double>(total) / (1024.0 * 1024.0);
  }
  std::string model_desc;
  const nn::FgnModel model = benchmark_model(o, 0.05f, 0.002f, &model_desc);

  const auto t_start = std::chrono::steady_clock::now();
  auto elapsed = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count(); };
  std::vector<SizeRow> rows;
  std::string stop_reason;
  // A column refused up front by its solver's memory estimate (OutOfDeviceMemory) stays out of the
  // larger sizes; the study goes on while any column runs (the fused FGN fits where the
  // layer-by-layer one does not).
  std::string refused[col_count];
  std::size_t refused_at[col_count] = {};
  double mib_per_particle = 0, s_per_particle_step = 0;  // from the last size, to predict the next

  for (const std::size_t n : sizes) {
    const bool large = n > 1000000;
    const int warmup = o.warmup > 0 ? o.warmup : (o.quick ? 1 : large ? 2 : 5);
    const int steps = o.steps > 0 ? o.steps : (o.quick ? 3 : large ? 5 : 30);
    const int places = large ? 1 : placements;
    const HostParticles probe = build_particles(dam_collapse_scene(n, 0));
    const std::size_t particles = probe.size();
    if (gpu && mib_per_particle > 0 && mib_per_particle * particles > 0.85 * total_mib) {
      stop_reason = "stopped before " + fmt_count(n) + " fluid particles: about " +
                    fmt(mib_per_particle * particles / 1024.0) + " GiB needed of " + fmt(total_mib / 1024.0) + " GiB";
      break;
    }
    const double predicted = s_per_particle_step * particles * (warmup + steps + 3) * places * (gpu ? 4 : 3);
    if (!rows.empty() && elapsed() + predicted > budget_s) {
      stop_reason = "stopped before " + fmt_count(n) + " fluid particles: predicted " + fmt(predicted) +
                    " s would exceed the suite's " + fmt(budget_s) + " s budget";
      break;
    }
    SizeRow row;
    row.fluid = probe.counts().fluid;
    row.particles = particles;
    row.placements = places;
    std::vector<double> ms[col_count];
    double iterations = 0;
    int iteration_steps = 0;
    bool out_of_memory = false;
    for (int p = 0; p < places && !out_of_memory; ++p) {
      const Scene scene = dam_collapse_scene(n, places == 1 ? 0 : static_cast<std::uint64_t>(p + 1));
      const HostParticles initial = build_particles(scene);
      if (o.verbose)
        std::fprintf(stderr, "fgn bench scaling: %s fluid (%s particles), placement %d/%d\n",
                     fmt_count(initial.counts().fluid).c_str(), fmt_count(initial.size()).c_str(), p + 1, places);
      try {
        for (int c = 0; c < col_count; ++c) {
          if ((c == col_fgn_fused && !gpu) || !refused[c].empty()) continue;
          const detail::AllocationPeak memory(MemorySpace::device);  // the solver's device buffers at most
          StepTiming t;
          try {
            if (c == col_fgn || c == col_fgn_fused) {
              FgnSolver solver(ctx, scene, initial, model, model_desc);
              solver.set_fused_inference(c == col_fgn_fused);
              t = time_steps(ctx, warmup, steps, [&] { solver.step(); });
            } else {
              Scene sc = scene;
              if (c == col_mps_paper) {
                sc.solver.mps.cg_tolerance = 0.1;
                sc.solver.mps.cg_relative = false;
                sc.solver.mps.cg_max_iterations = 10;
              }
              MpsSolver solver(ctx, sc, initial);
              t = time_steps(ctx, warmup, steps, [&] {
                solver.step();
                if (c == col_mps) {
                  iterations += solver.last_stats().cg_iterations;
                  ++iteration_steps;
                }
              });
            }
          } catch (const OutOfDeviceMemory& e) {  // refused up front by the solver's estimate
            refused[c] = e.what();
            refused_at[c] = n;
            ms[c].clear();
            row.ran[c] = false;
            continue;
          }
          ms[c].push_back(t.median_ms);
          row.mib[c] = std::max(row.mib[c], memory.mib());
          row.ran[c] = true;
        }
      } catch (const DeviceError& e) {
        out_of_memory = true;
        stop_reason = "stopped at " + fmt_count(n) + " fluid particles: " + e.what();
      }
    }
    if (!out_of_memory && std::none_of(std::begin(row.ran), std::end(row.ran), [](bool b) { return b; })) {
      out_of_memory = true;
      stop_reason = "stopped at " + fmt_count(n) + " fluid particles: every solver is refused by its memory estimate";
    }
    if (out_of_memory) break;
    for (int c = 0; c < col_count; ++c) {
      if (!row.ran[c]) continue;
      row.ms[c] = median(ms[c]);
      row.ms_lo[c] = *std::min_element(ms[c].begin(), ms[c].end());
      row.ms_hi[c] = *std::max_element(ms[c].begin(), ms[c].end());
    }
    row.cg_iterations = iteration_steps ? iterations / iteration_steps : 0;
    double step_ms = 0;
    for (int c = 0; c < col_count; ++c) step_ms = std::max(step_ms, row.ms[c]);
    s_per_particle_step = 1e-3 * step_ms / static_cast<double>(particles);
    mib_per_particle = 0;
    for (int c = 0; c < col_count; ++c) mib_per_particle = std::max(mib_per_particle, row.mib[c] / particles);
    rows.push_back(row);
  }

  SuiteResult r;
  r.name = "scaling";
  Table t;
  t.title = "ms per step against fluid particles (dam collapse, median over placements)";
  t.header = {"fluid", "all particles", "placements"};
  for (int c = 0; c < col_count; ++c)
    if (c != col_fgn_fused || gpu) t.header.push_back(std::string(kColName[c]) + " [ms]");
  t.header.insert(t.header.end(), {"CG it. (rtol)", "MPS rtol / FGN", "MPS paper / FGN", "FGN fluid particles/s"});
  if (gpu) t.header.insert(t.header.end(), {"FGN MiB", "MPS MiB", "MPS bytes/particle"});
  for (const SizeRow& s : rows) {
    std::vector<std::string> cells{fmt_count(s.fluid), fmt_count(s.particles), std::to_string(s.placements)};
    for (int c = 0; c < col_count; ++c) {
      if (c == col_fgn_fused && !gpu) continue;
      if (!s.ran[c]) {
        cells.push_back("refused");
        continue;
      }
      cells.push_back(s.placements > 1 ? fmt(s.ms[c]) + " (" + fmt(s.ms_lo[c]) + "–" + fmt(s.ms_hi[c]) + ")"
                                       : fmt(s.ms[c]));
    }
    // The faster FGN variant that ran (0: none).
    double f = 0;
    for (const int c : {col_fgn, col_fgn_fused})
      if (s.ran[c] && (f == 0 || s.ms[c] < f)) f = s.ms[c];
    const auto ratio = [&](int c) { return f > 0 && s.ran[c] ? fmt(s.ms[c] / f) + "×" : std::string("—"); };
    cells.push_back(s.ran[col_mps] ? fmt(s.cg_iterations) : std::string("—"));
    cells.push_back(ratio(col_mps));
    cells.push_back(ratio(col_mps_paper));
    cells.push_back(f > 0 ? fmt_count(static_cast<std::size_t>(std::llround(1e3 * static_cast<double>(s.fluid) / f)))
                          : std::string("—"));
    if (gpu) {
      cells.push_back(fmt(std::max(s.mib[col_fgn], s.mib[col_fgn_fused])));
      cells.push_back(fmt(s.mib[col_mps]));
      cells.push_back(fmt(s.mib[col_mps] * 1024.0 * 1024.0 / static_cast<double>(s.particles)));
    }
    t.rows.push_back(cells);
  }
  std::string refusals;
  for (int c = 0; c < col_count; ++c)
    if (!refused[c].empty())
      refusals += std::string(kColName[c]) + " refused from " + fmt_count(refused_at[c]) + " fluid particles on: " +
                  refused[c] + ". ";
  t.notes = "FGN with " + model_desc + (gpu ? "; ratios use the faster FGN variant" : "") +
            ". Placements: the column moved along x by a random offset (seeded) within one column width. " +
            refusals + (stop_reason.empty() ? std::string() : stop_reason + ". ") +
            "Paper (GTX 1080 Ti): FGN 5–8× faster than MPS across resolutions.";
  r.tables.push_back(t);

  r.data["model"] = model_desc;
  r.data["stop_reason"] = stop_reason;
  for (int c = 0; c < col_count; ++c)
    if (!refused[c].empty()) r.data["refused"][kColName[c]] = {{"from_fluid", refused_at[c]}, {"reason", refused[c]}};
  r.data["rows"] = nlohmann::json::array();
  for (const SizeRow& s : rows) {
    nlohmann::json j = {{"fluid", s.fluid}, {"particles", s.particles}, {"placements", s.placements},
                        {"cg_iterations", s.cg_iterations}};
    for (int c = 0; c < col_count; ++c) {
      if (!s.ran[c]) continue;
      j[kColName[c]] = {{"median_ms", s.ms[c]}, {"min_ms", s.ms_lo[c]}, {"max_ms", s.ms_hi[c]}, {"device_mib", s.mib[c]}};
    }
    r.data["rows"].push_back(j);
  }

  if (!o.out_dir.empty() && !rows.empty()) {
    Plot p("Time per step against fluid particles");
    p.set_x_label("fluid particles").set_y_label("ms per step");
    p.set_x_scale(AxisScale::log10).set_y_scale(AxisScale::log10);
    for (int c = 0; c < col_count; ++c) {
      if (c == col_fgn_fused && !gpu) continue;
      std::vector<double> x, y;
      for (const SizeRow& s : rows) {
        if (!s.ran[c]) continue;
        x.push_back(static_cast<double>(s.fluid));
        y.push_back(s.ms[c]);
      }
      SeriesStyle style;
      style.marker = Marker::circle;
      p.add_series(kColName[c], x, y, style);
    }
    p.save(o.out_dir + "/scaling.png", 900, 600);
    r.plots.push_back("scaling.png");
  }
  return r;
}

}  // namespace fgn::bench
