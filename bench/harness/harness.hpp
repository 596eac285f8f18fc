// The benchmark harness behind `fgn bench` (host/cli/cmd_bench.cpp): named suites that time the
// solvers and score them, each returning tables (Markdown), machine-readable rows (JSON) and plots
// (PNG) that the command writes into a results folder.
//
//   breakdown  per-stage time of an FGN and an MPS step on the 30k dam collapse (paper Table 5)
//   scaling    ms per step of FGN and MPS from 4k to 1M fluid particles and beyond (paper Fig. 10)
//   accuracy   run time against error of MPS and FGN settings, scored against a high-accuracy MPS
//              reference; the Pareto front
//   kernels    neighbour search, fused message passing, MLP throughput and CG iteration against the
//              machine's measured limits (bandwidth, arithmetic peak)
//   features   the cost of each optional stage: the dam collapse plain and with a static obstacle, an
//              emitter and a sink, a moving container
//
// Timing rules (all suites): warm-up steps first, then per-step times taken on the host around a
// step that ends with its work done on the device (the solvers synchronise; `time_steps` also
// synchronises the stream), the median reported; device events around the whole timed region give
// the mean, which the median must not undercut by much (a check against host-clock artefacts). All
// rows of one table come from one process on one machine.
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "fgn/backend.hpp"
#include "fgn/context.hpp"
#include "fgn/detail/runtime.hpp"
#include "fgn/nn/model.hpp"
#include "fgn/scene.hpp"
#include "fgn/timer.hpp"

namespace fgn::bench {

struct Options {
  Backend backend = Backend::cpu;
  bool quick = false;          // small sizes and few steps: tests the harness itself (CI)
  std::string model;           // FGN model file; empty: the shipped model, else the paper's architecture untrained
  int steps = 0;               // timed steps per measurement (0: the suite's default)
  int warmup = 0;              // warm-up steps (0: the suite's default)
  int placements = 0;          // scaling: random placements per size (0: 5, quick: 2)
  std::size_t max_fluid = 0;   // scaling: largest fluid count tried (0: as far as memory and time allow)
  std::uint64_t seed = 1;
  std::string out_dir;         // where plots are written (the command writes the tables and JSON)
  bool verbose = true;         // progress lines on stderr
};

// A Markdown table: header and rows of already formatted cells.
struct Table {
  std::string title;
  std::vector<std::string> header;
  std::vector<std::vector<std::string>> rows;
  std::string notes;           // printed under the table
  std::string markdown() const;
};

struct SuiteResult {
  std::string name;
  std::vector<Table> tables;
  nlohmann::json data = nlohmann::json::object();  // the suite's rows, machine-readable
  std::vector<std::string> plots;                  // PNG files written, relative to out_dir
};

SuiteResult run_breakdown(const Options& options);
SuiteResult run_scaling(const Options& options);
SuiteResult run_accuracy(const Options& options);
SuiteResult run_kernels(const Options& options);
SuiteResult run_features(const Options& options);

// The suites by name, in the order `fgn bench all` runs them.
struct SuiteEntry {
  const char* name;
  const char* summary;
  SuiteResult (*run)(const Options&);
};
const std::vector<SuiteEntry>& suites();

// ---- Shared pieces of the suites -----------------------------------------------------------------

// Timing of repeated steps of one solver.
struct StepTiming {
  int steps = 0;
  double median_ms = 0, mean_ms = 0, min_ms = 0, max_ms = 0;  // host clock, per step
  double event_mean_ms = 0;           // device events around the timed region / steps (GPU), else = mean
  std::vector<std::string> stage_names;
  std::vector<double> stage_ms;       // per step, from a separate timed pass with stage timing on
  double device_mib = 0;              // GPU memory the solver holds (0 on the CPU)
  nlohmann::json json() const;
};

// Times `step` (one solver step) `steps` times after `warmup` steps: per-step host times around
// `step` plus a stream synchronisation, and device events around the timed region. Fills everything
// but the stage breakdown and the memory.
StepTiming time_steps(Context& ctx, int warmup, int steps, const std::function<void()>& step);

// time_steps on a solver (MpsSolver or FgnSolver), then `stage_steps` more steps with its stage timer
// on for the breakdown. `after_step` (optional) runs after every timed step of the first pass (to
// gather the solver's statistics).
template <class Solver>
StepTiming time_solver(Context& ctx, Solver& solver, int warmup, int steps, int stage_steps,
                       const std::function<void()>& after_step = {}) {
  int calls = 0;
  StepTiming t = time_steps(ctx, warmup, steps, [&] {
    solver.step();
    if (calls++ >= warmup && after_step) after_step();
  });
  solver.enable_timing(true);
  solver.reset_timing();
  for (int s = 0; s < stage_steps; ++s) solver.step();
  if (const auto* timer = solver.timer()) {
    for (int k = 0; k < timer->num_stages(); ++k) {
      t.stage_names.push_back(timer->stage_name(k));
      t.stage_ms.push_back(timer->steps() > 0 ? timer->total_ms(k) / static_cast<double>(timer->steps()) : 0.0);
    }
  }
  solver.enable_timing(false);
  return t;
}

// The model the timing suites run FGN with: Options::model, else the shipped model when it exists
// and matches l0, else the paper's architecture with fresh weights (outputs scaled down so the flow
// stays physical; the cost of a step does not depend on the weights). `description` says which.
nn::FgnModel benchmark_model(const Options& options, float l0, float dt, std::string* description);

// A dam collapse with about `fluid` fluid particles at l0 = 0.05 m, dt = 2 ms: the layout of
// scenes/dam_collapse_30k.json (a 25:40:30 column in a tank 3.2 columns long, 1.34 high) scaled, with
// the column moved along x by a random offset of up to one column width taken from `seed` (seed 0:
// at the back wall, as in the shipped scenes).
Scene dam_collapse_scene(std::size_t fluid, std::uint64_t seed);

// Indices of the points not dominated in (cost, error), both minimised, ordered by cost. A point is
// dominated when another has cost and error no larger and one of them smaller. Non-finite points are
// never on the front.
std::vector<std::size_t> pareto_front(const std::vector<double>& cost, const std::vector<double>& error);

// One setting the accuracy suite scores against its high-accuracy MPS reference.
struct AccuracyCandidate {
  SolverSettings::Type solver = SolverSettings::Type::mps;
  float dt = 0.002f;            // s; must be a whole number of microseconds
  double cg_tolerance = 1e-5;   // MPS only, as MpsSettings
  bool cg_relative = true;
  int cg_max_iterations = 100;
  std::string note;             // shown with the setting ("training labels")
};
// The candidates run_accuracy scores: all of them, or the few of quick mode.
std::vector<AccuracyCandidate> accuracy_candidates(bool quick);
// The accuracy suite on the given candidates (run_accuracy(o) is this with accuracy_candidates(o.quick)).
SuiteResult run_accuracy(const Options& options, const std::vector<AccuracyCandidate>& candidates);

// Formatting of table cells.
std::string fmt(double v, int significant = 3);   // 3 significant digits, no exponent for 1e-3 … 1e6
std::string fmt_count(std::size_t n);             // 30,000

}  // namespace fgn::bench
