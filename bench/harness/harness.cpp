// Shared pieces of the benchmark suites: timing, the benchmark model and scenes, table formatting.
#include "harness/harness.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <numeric>
#include <random>

#include "fgn/build_info.hpp"
#include "fgn/detail/runtime.hpp"
#include "fgn/error.hpp"

namespace fgn::bench {

std::string Table::markdown() const {
  std::string s;
  if (!title.empty()) s += "### " + title + "\n\n";
  auto row = [&](const std::vector<std::string>& cells) {
    s += "|";
    for (std::size_t k = 0; k < header.size(); ++k) s += " " + (k < cells.size() ? cells[k] : std::string()) + " |";
    s += "\n";
  };
  row(header);
  s += "|";
  for (std::size_t k = 0; k < header.size(); ++k) s += "---|";
  s += "\n";
  for (const auto& r : rows) row(r);
  if (!notes.empty()) s += "\n" + notes + "\n";
  return s;
}

const std::vector<SuiteEntry>& suites() {
  static const std::vector<SuiteEntry> all = {
      {"breakdown", "per-stage time of an FGN and an MPS step, 30k dam collapse (paper Table 5)", &run_breakdown},
      {"scaling", "ms per step of FGN and MPS against fluid particles, with the FGN/MPS ratio (paper Fig. 10)", &run_scaling},
      {"accuracy", "run time against error of MPS and FGN settings; the Pareto front", &run_accuracy},
      {"kernels", "neighbour search, MLP, fused message passing and CG against the machine's limits", &run_kernels},
      {"features", "cost of each optional stage: the dam collapse plain, with an obstacle, inflow and outflow, a moving container", &run_features},
  };
  return all;
}

nlohmann::json StepTiming::json() const {
  nlohmann::json j = {{"steps", steps},         {"median_ms", median_ms}, {"mean_ms", mean_ms},
                      {"min_ms", min_ms},       {"max_ms", max_ms},       {"event_mean_ms", event_mean_ms},
                      {"device_mib", device_mib}};
  nlohmann::json stages = nlohmann::json::object();
  for (std::size_t k = 0; k < stage_names.size() && k < stage_ms.size(); ++k) stages[stage_names[k]] = stage_ms[k];
  j["stages_ms"] = stages;
  return j;
}

StepTiming time_steps(Context& ctx, int warmup, int steps, const std::function<void()>& step) {
  if (steps < 1) throw Error("benchmark: the number of timed steps must be at least 1 (got " + std::to_string(steps) + ")");
  for (int s = 0; s < warmup; ++s) step();
  ctx.synchronize();
  void* start = nullptr;
  void* stop = nullptr;
  if (ctx.is_cuda()) {
    start = detail::cuda::event_create();
    stop = detail::cuda::event_create();
    detail::cuda::event_record(start, ctx.stream());
  }
  std::vector<double> ms;
  ms.reserve(static_cast<std::size_t>(steps));
  for (int s = 0; s < steps; ++s) {
    const auto t0 = std::chrono::steady_clock::now();
    step();
    ctx.synchronize();
    ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
  }
  StepTiming t;
  t.steps = steps;
  if (ctx.is_cuda()) {
    detail::cuda::event_record(stop, ctx.stream());
    t.event_mean_ms = detail::cuda::event_elapsed_ms(start, stop) / steps;
    detail::cuda::event_destroy(start);
    detail::cuda::event_destroy(stop);
  }
  t.mean_ms = std::accumulate(ms.begin(), ms.end(), 0.0) / steps;
  if (!ctx.is_cuda()) t.event_mean_ms = t.mean_ms;
  std::sort(ms.begin(), ms.end());
  t.median_ms = ms.size() % 2 ? ms[ms.size() / 2] : 0.5 * (ms[ms.size() / 2 - 1] + ms[ms.size() / 2]);
  t.min_ms = ms.front();
  t.max_ms = ms.back();
  return t;
}

nn::FgnModel benchmark_model(const Options& options, float l0, float dt, std::string* description) {
  const std::string shipped = std::string(source_dir()) + "/models/fgn_default.h5";
  if (!options.model.empty()) {
    if (description) *description = options.model;
    return nn::load_model(options.model);
  }
  if (std::filesystem::exists(shipped)) {
    nn::FgnModel m = nn::load_model(shipped);
    if (std::abs(m.l0 - l0) <= 1e-6f * l0) {
      if (description) *description = "models/fgn_default.h5 (shipped)";
      return m;
    }
  }
  // The paper's architecture with fresh weights; the output scales keep the flow physical.
  nn::FgnModel m;
  m.l0 = l0;
  m.dt = dt;
  std::uint64_t seed = 1;
  for (nn::NetRole r : {nn::NetRole::advection, nn::NetRole::collision, nn::NetRole::pressure}) {
    nn::NetModel net = nn::new_net(r, nn::default_config(r), nn::default_cutoff(r), seed++);
    for (float& s : net.output_std) s = r == nn::NetRole::pressure ? 100.f : 1e-3f;
    m.slot(r) = net;
  }
  if (description) *description = "paper architecture, untrained weights";
  return m;
}

Scene dam_collapse_scene(std::size_t fluid, std::uint64_t seed) {
  if (fluid < 8) throw Error("benchmark: a dam collapse needs at least 8 fluid particles (asked for " + std::to_string(fluid) + ")");
  // Column cells nx : ny : nz = 25 : 40 : 30 (scenes/dam_collapse_30k.json).
  const double s = std::cbrt(static_cast<double>(fluid) / 30000.0);
  const int nx = std::max(2, static_cast<int>(std::lround(25 * s)));
  const int ny = std::max(2, static_cast<int>(std::lround(40 * s)));
  const int nz = std::max(2, static_cast<int>(std::lround(30 * s)));
  const int tank_x = static_cast<int>(std::lround(3.2 * nx)), tank_z = static_cast<int>(std::lround(1.34 * nz));
  int offset = 0;
  if (seed != 0) {
    std::mt19937_64 rng(seed);
    offset = static_cast<int>(rng() % static_cast<std::uint64_t>(nx + 1));
  }
  Scene sc;
  sc.name = "dam_collapse_" + std::to_string(static_cast<std::size_t>(nx) * ny * nz) + (seed ? "_p" + std::to_string(seed) : "");
  sc.description = "benchmark dam collapse (layout of scenes/dam_collapse_30k.json, scaled)";
  sc.physics.l0 = 0.05f;
  sc.physics.dt = 0.002f;
  const float l0 = sc.physics.l0, o = 0.5f * l0;
  sc.container.present = true;
  sc.container.interior = {{o, o, o}, {o + tank_x * l0, o + ny * l0, o + tank_z * l0}};
  sc.container.open_top = true;
  FluidBlock b;
  b.box = {{o + offset * l0, o, o}, {o + (offset + nx) * l0, o + ny * l0, o + nz * l0}};
  sc.fluid.push_back(b);
  sc.run.steps = 1000;
  return sc;
}

std::string fmt(double v, int significant) {
  if (!std::isfinite(v)) return std::isnan(v) ? "—" : (v > 0 ? "∞" : "−∞");
  if (v == 0) return "0";
  const double a = std::abs(v);
  char buf[64];
  if (a >= 1e-3 && a < 1e6) {
    const int digits = std::max(0, significant - 1 - static_cast<int>(std::floor(std::log10(a))));
    std::snprintf(buf, sizeof buf, "%.*f", digits, v);
  } else {
    std::snprintf(buf, sizeof buf, "%.*e", std::max(0, significant - 1), v);
  }
  return buf;
}

std::string fmt_count(std::size_t n) {
  std::string digits = std::to_string(n), out;
  for (std::size_t k = 0; k < digits.size(); ++k) {
    if (k > 0 && (digits.size() - k) % 3 == 0) out += ',';
    out += digits[k];
  }
  return out;
}

}  // namespace fgn::bench
