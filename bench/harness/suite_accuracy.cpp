// Suite "accuracy" (time against error): which solver and settings reach a given accuracy fastest.
// A high-accuracy MPS run (a quarter of the scene's dt, CG relative tolerance 1e-8) is the reference;
// every candidate setting of MPS and FGN runs the same scene from the same particles for the same
// simulated time, timed over its steps only, and is scored at common comparison times by the
// asymmetric Chamfer distance of its fluid to the reference's, and by its own density deviation and
// velocity divergence next to the reference's. The Pareto front over (run time, Chamfer) answers the
// question; unstable candidates are reported and left off it.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <limits>
#include <numeric>
#include <optional>
#include <string>
#include <vector>

#include "fgn/build_info.hpp"
#include "fgn/error.hpp"
#include "fgn/evaluation.hpp"
#include "fgn/fgn_solver.hpp"
#include "fgn/mps.hpp"
#include "fgn/mps_constants.hpp"
#include "fgn/nn/model.hpp"
#include "fgn/plot.hpp"
#include "harness/harness.hpp"

namespace fgn::bench {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// The reference: MPS at scene dt / 4 with a CG solve converged far below the candidates'.
constexpr int kReferenceDtDivisor = 4;
constexpr double kReferenceTolerance = 1e-8;
constexpr int kReferenceMaxIterations = 1000;

// A time step as a whole number of microseconds, so that comparison times can be chosen to land on
// whole steps of every solver (float time steps such as 0.002f are not exact in seconds).
std::int64_t dt_microseconds(float dt, const char* what) {
  const double us = static_cast<double>(dt) * 1e6;
  const auto n = static_cast<std::int64_t>(std::llround(us));
  FGN_EXPECTS(dt > 0 && n > 0 && std::abs(us - static_cast<double>(n)) < 1e-3, "accuracy suite: the time step of ", what,
              " (", dt, " s) must be a positive whole number of microseconds");
  return n;
}

// "1e-05" -> "1e-5": CG tolerances as people write them.
std::string tolerance_text(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", v);
  std::string s = buf;
  const std::size_t e = s.find("e-0");
  if (e != std::string::npos) s.erase(e + 2, 1);
  const std::size_t p = s.find("e+0");
  if (p != std::string::npos) s.erase(p + 1, 2);
  return s;
}

std::string ms_text(double seconds) { return fmt(1e3 * seconds) + " ms"; }

bool is_mps(const AccuracyCandidate& c) { return c.solver == SolverSettings::Type::mps; }

std::string cg_text(const AccuracyCandidate& c, bool ascii) {
  if (!is_mps(c)) return ascii ? "" : "—";
  return std::string(c.cg_relative ? "rtol " : "atol ") + tolerance_text(c.cg_tolerance) + (ascii ? " <=" : " ≤ ") +
         std::to_string(c.cg_max_iterations) + " it.";
}

// Legend label of a candidate (the plot's font covers ASCII).
std::string plot_label(const AccuracyCandidate& c) {
  std::string s = std::string(is_mps(c) ? "MPS" : "FGN") + " dt " + fmt(1e3 * c.dt) + " ms";
  if (is_mps(c)) s += ", " + cg_text(c, true);
  return s;
}

// Fluid positions and velocities of a state, on the host (the set is ordered dummy, wall, fluid).
struct FluidState {
  std::vector<Vec3> x, u;
  Span<const Vec3> positions() const { return {x.data(), x.size()}; }
  Span<const Vec3> velocities() const { return {u.data(), u.size()}; }
};

FluidState fluid_state(const ParticleSet& ps) {
  const std::size_t first = ps.fluid_begin(), n = ps.fluid_count();
  const std::vector<Vec3> x = ps.position.to_host(), u = ps.velocity.to_host();
  FluidState s;
  s.x.assign(x.begin() + static_cast<std::ptrdiff_t>(first), x.begin() + static_cast<std::ptrdiff_t>(first + n));
  s.u.assign(u.begin() + static_cast<std::ptrdiff_t>(first), u.begin() + static_cast<std::ptrdiff_t>(first + n));
  return s;
}

// How far a run got and what its steps cost.
struct RunOutcome {
  double seconds = 0;           // wall clock of the steps alone
  std::int64_t steps = 0;
  std::vector<double> step_ms;  // each step's share of it (its spread shows a machine's load spikes)
  std::size_t reached = 0;      // comparison times reached
  bool stable = true;
  double failed_at = kNaN;      // s: time the failing step would have reached
  std::string message;
};

// Steps `solver` (time step dt_us) to each comparison time in turn. Only the steps are timed, each
// from its start until the context is synchronised after it (the solvers synchronise within a step
// anyway); `after_step` (cheap: reading the solver's step statistics) and `at_time(k, particles)`
// run outside the clock.
template <class Solver>
RunOutcome advance(Context& ctx, Solver& solver, std::int64_t dt_us, const std::vector<std::int64_t>& times_us,
                   const std::function<void(std::size_t, const ParticleSet&)>& at_time,
                   const std::function<void()>& after_step) {
  RunOutcome r;
  ctx.synchronize();
  for (std::size_t k = 0; k < times_us.size(); ++k) {
    const std::int64_t target = times_us[k] / dt_us;
    while (solver.steps_taken() < target) {
      const auto t0 = std::chrono::steady_clock::now();
      try {
        solver.step();
        ctx.synchronize();
      } catch (const SimulationError& e) {
        r.stable = false;
        r.failed_at = static_cast<double>(e.step()) * 1e-6 * static_cast<double>(dt_us);
        r.message = e.what();
        return r;
      }
      const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
      r.step_ms.push_back(ms);
      r.seconds += 1e-3 * ms;
      ++r.steps;
      if (after_step) after_step();
    }
    at_time(k, solver.particles());
    r.reached = k + 1;
  }
  return r;
}

double median_of(std::vector<double> v) {
  if (v.empty()) return kNaN;
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

double mean_of(const std::vector<double>& v) {
  if (v.empty()) return kNaN;
  return std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(v.size());
}

double ratio(double a, double b) { return b > 0 ? a / b : kNaN; }

// One candidate's run and scores.
struct Row {
  AccuracyCandidate c;
  enum class Status { ok, unstable, not_run } status = Status::ok;
  std::string message;             // why it did not run, or the solver's report of the instability
  RunOutcome run;
  double cg_iterations = 0;        // MPS: summed over the steps
  std::vector<double> chamfer_m, density_deviation, divergence;  // per comparison time reached
  std::vector<std::size_t> fluid;
  double chamfer_mean_mm = kNaN, density_deviation_mean = kNaN, divergence_mean = kNaN;
  bool on_front = false;

  bool scored() const { return status == Status::ok; }
};

}  // namespace

std::vector<std::size_t> pareto_front(const std::vector<double>& cost, const std::vector<double>& error) {
  FGN_EXPECTS(cost.size() == error.size(), "pareto_front: ", cost.size(), " costs but ", error.size(), " errors");
  std::vector<std::size_t> order;
  for (std::size_t i = 0; i < cost.size(); ++i)
    if (std::isfinite(cost[i]) && std::isfinite(error[i])) order.push_back(i);
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
    if (cost[a] != cost[b]) return cost[a] < cost[b];
    if (error[a] != error[b]) return error[a] < error[b];
    return a < b;
  });
  // Sweep by cost. Within a group of equal cost only the smallest error can be on the front, and it is
  // when every cheaper point has a larger error; equal points do not dominate each other.
  std::vector<std::size_t> front;
  double best = std::numeric_limits<double>::infinity();  // smallest error of the cheaper groups
  for (std::size_t g = 0; g < order.size();) {
    std::size_t end = g;
    while (end < order.size() && cost[order[end]] == cost[order[g]]) ++end;
    const double group_min = error[order[g]];
    if (group_min < best) {
      for (std::size_t k = g; k < end && error[order[k]] == group_min; ++k) front.push_back(order[k]);
      best = group_min;
    }
    g = end;
  }
  return front;
}

std::vector<AccuracyCandidate> accuracy_candidates(bool quick) {
  using T = SolverSettings::Type;
  const AccuracyCandidate training{T::mps, 0.002f, 1e-5, true, 100, "training labels"};
  const AccuracyCandidate paper{T::mps, 0.002f, 0.1, false, 10, "paper's benchmark"};
  const AccuracyCandidate fgn2{T::fgn, 0.002f, 0, true, 0, ""};
  if (quick) return {training, paper, fgn2};
  return {training,
          AccuracyCandidate{T::mps, 0.002f, 1e-3, true, 100, ""},
          paper,
          AccuracyCandidate{T::mps, 0.001f, 1e-5, true, 100, ""},
          AccuracyCandidate{T::mps, 0.004f, 1e-5, true, 100, ""},
          fgn2,
          AccuracyCandidate{T::fgn, 0.004f, 0, true, 0, ""},
          AccuracyCandidate{T::fgn, 0.008f, 0, true, 0, ""}};
}

SuiteResult run_accuracy(const Options& o) { return run_accuracy(o, accuracy_candidates(o.quick)); }

SuiteResult run_accuracy(const Options& o, const std::vector<AccuracyCandidate>& candidates) {
  // The scene, the simulated time and the comparison spacing.
  const Scene scene = o.quick ? dam_collapse_scene(500, 0)
                              : load_scene(std::string(source_dir()) + "/scenes/dam_collapse_4k.json");
  const double t_sim = o.quick ? 0.06 : 1.0;
  const double spacing = o.quick ? 0.02 : 0.1;
  const HostParticles initial = build_particles(scene);
  const LatticeConstants lattice = initial_lattice_constants(initial, scene.physics.l0, scene.solver.mps.re_number_density,
                                                             scene.solver.mps.re_laplacian);
  Context ctx(o.backend);
  auto log = [&](const std::string& line) {
    if (o.verbose) std::fprintf(stderr, "fgn bench accuracy: %s\n", line.c_str());
  };

  Scene ref_scene = scene;
  ref_scene.solver.type = SolverSettings::Type::mps;
  ref_scene.physics.dt = scene.physics.dt / static_cast<float>(kReferenceDtDivisor);
  ref_scene.solver.mps.cg_tolerance = kReferenceTolerance;
  ref_scene.solver.mps.cg_relative = true;
  ref_scene.solver.mps.cg_max_iterations = kReferenceMaxIterations;
  const std::int64_t ref_dt_us = dt_microseconds(ref_scene.physics.dt, "the reference");

  // Comparison times: every `spacing` seconds and t_sim itself, each rounded to the nearest multiple
  // of the least common multiple of all time steps, so that every solver reaches it in whole steps
  // (full mode: 0.104, 0.2, 0.304, … 1.0 s on the 8 ms grid).
  std::int64_t grid_us = ref_dt_us;
  std::vector<std::int64_t> cand_dt_us;
  for (const AccuracyCandidate& c : candidates) {
    cand_dt_us.push_back(dt_microseconds(c.dt, is_mps(c) ? "an MPS candidate" : "an FGN candidate"));
    grid_us = std::lcm(grid_us, cand_dt_us.back());
  }
  std::vector<std::int64_t> times_us;
  const auto spacing_us = static_cast<std::int64_t>(std::llround(spacing * 1e6));
  const auto t_sim_us = static_cast<std::int64_t>(std::llround(t_sim * 1e6));
  auto add_time = [&](std::int64_t t) {
    const std::int64_t rounded = std::max<std::int64_t>(1, (t + grid_us / 2) / grid_us) * grid_us;
    if (times_us.empty() || rounded > times_us.back()) times_us.push_back(rounded);
  };
  for (std::int64_t t = spacing_us; t < t_sim_us; t += spacing_us) add_time(t);
  add_time(t_sim_us);
  std::vector<double> times;
  for (std::int64_t t : times_us) times.push_back(1e-6 * static_cast<double>(t));
  const double t_end = times.back();

  // The reference run: its states at the comparison times and their own metrics.
  log("reference MPS, dt " + ms_text(ref_scene.physics.dt) + ", CG rtol " + tolerance_text(kReferenceTolerance) +
      " ≤ " + std::to_string(kReferenceMaxIterations) + " it., " + fmt_count(initial.counts().fluid) + " fluid particles, " +
      fmt(t_end) + " s simulated");
  std::vector<FluidState> ref_states(times.size());
  std::vector<FieldMetrics> ref_metrics(times.size());
  double ref_iterations = 0;
  int ref_unconverged = 0;
  RunOutcome ref_run;
  {
    MpsSolver solver(ctx, ref_scene, initial);
    ref_run = advance(
        ctx, solver, ref_dt_us, times_us,
        [&](std::size_t k, const ParticleSet& ps) {
          ref_states[k] = fluid_state(ps);
          ref_metrics[k] = field_metrics(scene, lattice, initial, ref_states[k].positions(), ref_states[k].velocities());
          log("  reference at t = " + fmt(times[k]) + " s");
        },
        [&] {
          ref_iterations += solver.last_stats().cg_iterations;
          if (!solver.last_stats().cg_converged) ++ref_unconverged;
        });
  }
  if (!ref_run.stable)
    throw Error("accuracy suite: the reference MPS run went unstable at t = " + fmt(ref_run.failed_at) +
                " s: " + ref_run.message);
  std::vector<double> ref_dd, ref_div;
  for (const FieldMetrics& m : ref_metrics) {
    ref_dd.push_back(m.density_deviation_mean);
    ref_div.push_back(m.divergence_mean);
  }
  const double ref_dd_mean = mean_of(ref_dd), ref_div_mean = mean_of(ref_div);
  const double ref_it_per_step = ref_iterations / static_cast<double>(std::max<std::int64_t>(1, ref_run.steps));

  // The FGN model: Options::model, else the shipped one when present. An untrained network says
  // nothing about accuracy, so without a trained model the FGN candidates are not run.
  const bool any_fgn = std::any_of(candidates.begin(), candidates.end(), [](const auto& c) { return !is_mps(c); });
  std::optional<nn::FgnModel> model;
  std::string model_path, model_problem;
  if (any_fgn) {
    const std::string shipped = std::string(source_dir()) + "/models/fgn_default.h5";
    model_path = o.model.empty() ? shipped : o.model;
    if (o.model.empty() && !std::filesystem::exists(shipped)) {
      model_problem = "no trained model (models/fgn_default.h5 is missing; pass one with --model)";
    } else {
      model = nn::load_model(model_path);  // an explicit model that cannot be read is an input error
      try {
        nn::check_model_for_scene(*model, model_path, scene);
      } catch (const Error& e) {
        model_problem = e.what();
        model.reset();
      }
    }
  }

  // The candidates.
  std::vector<Row> rows;
  for (std::size_t i = 0; i < candidates.size(); ++i) {
    Row row;
    row.c = candidates[i];
    Scene sc = scene;
    sc.physics.dt = row.c.dt;
    sc.solver.type = row.c.solver;
    if (is_mps(row.c)) {
      sc.solver.mps.cg_tolerance = row.c.cg_tolerance;
      sc.solver.mps.cg_relative = row.c.cg_relative;
      sc.solver.mps.cg_max_iterations = row.c.cg_max_iterations;
    }
    const std::string label = plot_label(row.c);
    auto score = [&](std::size_t k, const ParticleSet& ps) {
      const FluidState s = fluid_state(ps);
      row.chamfer_m.push_back(chamfer_distance(s.positions(), ref_states[k].positions()));
      const FieldMetrics m = field_metrics(scene, lattice, initial, s.positions(), s.velocities());
      row.density_deviation.push_back(m.density_deviation_mean);
      row.divergence.push_back(m.divergence_mean);
      row.fluid.push_back(s.x.size());
    };
    if (!is_mps(row.c) && !model) {
      row.status = Row::Status::not_run;
      row.message = model_problem;
      log(label + ": not run (" + model_problem + ")");
      rows.push_back(row);
      continue;
    }
    log(label + " ...");
    if (is_mps(row.c)) {
      MpsSolver solver(ctx, sc, initial);
      row.run = advance(ctx, solver, cand_dt_us[i], times_us, score, [&] {
        row.cg_iterations += solver.last_stats().cg_iterations;
      });
    } else {
      FgnSolver solver(ctx, sc, initial, *model, model_path);
      row.run = advance(ctx, solver, cand_dt_us[i], times_us, score, {});
    }
    if (!row.run.stable) {
      row.status = Row::Status::unstable;
      row.message = row.run.message;
      log(label + ": unstable at t = " + fmt(row.run.failed_at) + " s (" + row.run.message + ")");
    } else {
      row.chamfer_mean_mm = 1e3 * mean_of(row.chamfer_m);
      row.density_deviation_mean = mean_of(row.density_deviation);
      row.divergence_mean = mean_of(row.divergence);
      log(label + ": " + fmt(row.run.seconds) + " s of steps, Chamfer " + fmt(row.chamfer_mean_mm) + " mm");
    }
    rows.push_back(row);
  }

  // The front over (run time, mean Chamfer) of the candidates that ran to the end.
  std::vector<double> cost, error;
  for (const Row& r : rows) {
    cost.push_back(r.scored() ? r.run.seconds / t_end : kNaN);
    error.push_back(r.scored() ? r.chamfer_mean_mm : kNaN);
  }
  const std::vector<std::size_t> front = pareto_front(cost, error);
  for (std::size_t i : front) rows[i].on_front = true;

  // Tables.
  SuiteResult result;
  result.name = "accuracy";
  std::string times_text;
  for (std::size_t k = 0; k < times.size(); ++k) {
    if (k > 0) times_text += ", ";
    if (times.size() > 6 && k == 3) {
      times_text += "…, " + fmt(times.back());
      break;
    }
    times_text += fmt(times[k]);
  }
  const std::string setup = scene.name + " (" + fmt_count(initial.counts().fluid) + " fluid / " +
                            fmt_count(initial.size()) + " particles), " + fmt(t_end) + " s simulated, " +
                            device_description(o.backend);
  Table t;
  t.title = "Run time against error: " + setup;
  t.header = {"solver", "dt [ms]", "CG", "CG it./step", "ms/step (median)", "s per simulated s", "Chamfer mean [mm]",
              "density dev. mean (× ref)", "divergence mean [1/s] (× ref)", "on front", "status"};
  for (const Row& r : rows) {
    std::string cg = cg_text(r.c, false);
    if (!r.c.note.empty()) cg += " (" + r.c.note + ")";
    std::vector<std::string> cells = {is_mps(r.c) ? "MPS" : "FGN", fmt(1e3 * r.c.dt), cg};
    if (r.scored()) {
      const double steps = static_cast<double>(std::max<std::int64_t>(1, r.run.steps));
      cells.push_back(is_mps(r.c) ? fmt(r.cg_iterations / steps) : "—");
      cells.push_back(fmt(1e3 * r.run.seconds / steps) + " (" + fmt(median_of(r.run.step_ms)) + ")");
      cells.push_back(fmt(r.run.seconds / t_end));
      cells.push_back(fmt(r.chamfer_mean_mm));
      cells.push_back(fmt(r.density_deviation_mean) + " (" + fmt(ratio(r.density_deviation_mean, ref_dd_mean)) + "×)");
      cells.push_back(fmt(r.divergence_mean) + " (" + fmt(ratio(r.divergence_mean, ref_div_mean)) + "×)");
      cells.push_back(r.on_front ? "yes" : "no");
      cells.push_back("ok");
    } else {
      for (int k = 0; k < 6; ++k) cells.push_back("—");
      cells.push_back("no");
      cells.push_back(r.status == Row::Status::unstable ? "unstable at t = " + fmt(r.run.failed_at) + " s"
                                                        : "not run: " + r.message);
    }
    t.rows.push_back(cells);
  }
  t.notes = "Reference: MPS at dt = " + ms_text(ref_scene.physics.dt) + ", CG rtol " +
            tolerance_text(kReferenceTolerance) + " ≤ " + std::to_string(kReferenceMaxIterations) + " it. (" +
            fmt(ref_it_per_step) + " it./step" +
            (ref_unconverged > 0 ? ", " + std::to_string(ref_unconverged) + " steps at the cap" : std::string()) +
            "; " + fmt(ref_run.seconds / t_end) + " s per simulated s); its density deviation mean " + fmt(ref_dd_mean) +
            ", divergence mean " + fmt(ref_div_mean) + " 1/s. Errors are means over the comparison times t = " +
            times_text + " s (every " + fmt(spacing) + " s, rounded to multiples of " + ms_text(1e-6 * static_cast<double>(grid_us)) +
            ", whole steps of every dt). Chamfer: mean distance " +
            "from each candidate fluid particle to the nearest reference one. Run time: wall clock of the steps " +
            "alone, first steps included (no copies, no metrics); ms/step is its mean, the median in brackets (a mean far above " +
            "the median means a few slow steps: first-step set-up, or a busy machine). An unstable candidate is left off the front.";
  if (any_fgn)
    t.notes += model ? " FGN model: " + (o.model.empty() ? std::string("models/fgn_default.h5 (shipped)") : o.model) +
                           ", trained at dt = " + ms_text(model->dt) + "; other dt run the same networks."
                     : " FGN not run: " + model_problem + ".";
  result.tables.push_back(t);

  Table ft;
  ft.title = "Pareto front (fastest first): " + scene.name;
  ft.header = {"#", "solver", "dt [ms]", "CG", "s per simulated s", "Chamfer mean [mm]"};
  for (std::size_t k = 0; k < front.size(); ++k) {
    const Row& r = rows[front[k]];
    ft.rows.push_back({std::to_string(k + 1), is_mps(r.c) ? "MPS" : "FGN", fmt(1e3 * r.c.dt), cg_text(r.c, false),
                       fmt(r.run.seconds / t_end), fmt(r.chamfer_mean_mm)});
  }
  if (front.empty()) ft.notes = "No candidate ran to the end.";
  result.tables.push_back(ft);

  // Machine-readable rows.
  nlohmann::json ref_times = nlohmann::json::array();
  for (std::size_t k = 0; k < times.size(); ++k)
    ref_times.push_back({{"t_s", times[k]},
                         {"density_deviation_mean", ref_metrics[k].density_deviation_mean},
                         {"divergence_mean", ref_metrics[k].divergence_mean},
                         {"fluid", ref_metrics[k].fluid}});
  result.data["scene"] = scene.name;
  result.data["fluid"] = initial.counts().fluid;
  result.data["particles"] = initial.size();
  result.data["backend"] = to_string(o.backend);
  result.data["device"] = device_description(o.backend);
  result.data["t_sim_s"] = t_end;
  result.data["comparison_times_s"] = times;
  result.data["reference"] = {{"solver", "mps"},
                              {"dt_s", ref_scene.physics.dt},
                              {"cg_tolerance", kReferenceTolerance},
                              {"cg_relative", true},
                              {"cg_max_iterations", kReferenceMaxIterations},
                              {"steps", ref_run.steps},
                              {"run_s", ref_run.seconds},
                              {"median_ms_per_step", median_of(ref_run.step_ms)},
                              {"first_step_ms", ref_run.step_ms.empty() ? kNaN : ref_run.step_ms.front()},
                              {"max_step_ms", ref_run.step_ms.empty() ? kNaN
                                                                      : *std::max_element(ref_run.step_ms.begin(), ref_run.step_ms.end())},
                              {"cg_iterations_per_step", ref_it_per_step},
                              {"steps_at_cap", ref_unconverged},
                              {"density_deviation_mean", ref_dd_mean},
                              {"divergence_mean", ref_div_mean},
                              {"per_time", ref_times}};
  // The shipped model by its path in the repository, so the result names no machine's folders.
  result.data["model"] = any_fgn && model ? nlohmann::json(o.model.empty() ? std::string("models/fgn_default.h5") : o.model)
                                          : nlohmann::json(nullptr);
  nlohmann::json jrows = nlohmann::json::array();
  for (const Row& r : rows) {
    nlohmann::json per_time = nlohmann::json::array();
    for (std::size_t k = 0; k < r.chamfer_m.size(); ++k)
      per_time.push_back({{"t_s", times[k]},
                          {"chamfer_mm", 1e3 * r.chamfer_m[k]},
                          {"density_deviation_mean", r.density_deviation[k]},
                          {"divergence_mean", r.divergence[k]},
                          {"fluid", r.fluid[k]}});
    const double steps = static_cast<double>(std::max<std::int64_t>(1, r.run.steps));
    nlohmann::json j = {
        {"label", plot_label(r.c)},
        {"solver", is_mps(r.c) ? "mps" : "fgn"},
        {"dt_s", r.c.dt},
        {"status", r.status == Row::Status::ok ? "ok" : r.status == Row::Status::unstable ? "unstable" : "not_run"},
        {"message", r.message},
        {"steps", r.run.steps},
        {"run_s", r.run.seconds},
        {"ms_per_step", r.run.steps > 0 ? 1e3 * r.run.seconds / steps : kNaN},
        {"median_ms_per_step", median_of(r.run.step_ms)},
        {"first_step_ms", r.run.step_ms.empty() ? kNaN : r.run.step_ms.front()},
        {"max_step_ms", r.run.step_ms.empty() ? kNaN : *std::max_element(r.run.step_ms.begin(), r.run.step_ms.end())},
        {"s_per_simulated_s", r.scored() ? r.run.seconds / t_end : kNaN},
        {"chamfer_mean_mm", r.chamfer_mean_mm},
        {"density_deviation_mean", r.density_deviation_mean},
        {"density_deviation_ratio", ratio(r.density_deviation_mean, ref_dd_mean)},
        {"divergence_mean", r.divergence_mean},
        {"divergence_ratio", ratio(r.divergence_mean, ref_div_mean)},
        {"on_front", r.on_front},
        {"per_time", per_time}};
    if (is_mps(r.c)) {
      j["cg_tolerance"] = r.c.cg_tolerance;
      j["cg_relative"] = r.c.cg_relative;
      j["cg_max_iterations"] = r.c.cg_max_iterations;
      j["cg_iterations_per_step"] = r.run.steps > 0 ? r.cg_iterations / steps : kNaN;
    }
    if (!r.c.note.empty()) j["note"] = r.c.note;
    if (r.status == Row::Status::unstable) j["unstable_at_s"] = r.run.failed_at;
    jrows.push_back(j);
  }
  result.data["rows"] = jrows;
  result.data["front"] = front;

  // The plot: every candidate that ran to the end, and the front through them.
  if (!o.out_dir.empty()) {
    Plot p("Run time against error: " + scene.name + ", " + fmt(t_end) + " s");
    p.set_x_label("run time [s per simulated s]").set_y_label("Chamfer distance to reference, mean [mm]");
    p.set_x_scale(AxisScale::log10);
    // The front as the staircase that bounds the attainable region: from each front point along
    // the cost axis at its error to the next point's cost, then down to that point.
    std::vector<double> fx, fy;
    for (std::size_t k = 0; k < front.size(); ++k) {
      if (k > 0) {
        fx.push_back(cost[front[k]]);
        fy.push_back(error[front[k - 1]]);
      }
      fx.push_back(cost[front[k]]);
      fy.push_back(error[front[k]]);
    }
    SeriesStyle front_style;
    front_style.colour = Rgba{150, 150, 150, 255};
    p.add_series("Pareto front", fx, fy, front_style);
    for (std::size_t i = 0; i < rows.size(); ++i) {
      if (!rows[i].scored()) continue;
      SeriesStyle s;
      s.line = false;
      s.marker = is_mps(rows[i].c) ? Marker::circle : Marker::triangle;
      s.marker_radius = 4.5;
      p.add_series(plot_label(rows[i].c), {cost[i]}, {error[i]}, s);
    }
    std::filesystem::create_directories(o.out_dir);
    p.save(o.out_dir + "/accuracy_pareto.png", 900, 600);
    result.plots.push_back("accuracy_pareto.png");
  }
  return result;
}

}  // namespace fgn::bench
