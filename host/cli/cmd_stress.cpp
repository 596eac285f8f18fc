// fgn stress: long rollouts of the shipped scenes with both solvers, the time-step sweep and the hard
// cases (fgn/stress.hpp), reported as stress.md and stress.json in a results folder.
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "atomic_file.hpp"
#include "cli/commands.hpp"
#include "fgn/backend.hpp"
#include "fgn/build_info.hpp"
#include "fgn/error.hpp"
#include "fgn/stress.hpp"

namespace fgn::cli {
namespace {

struct StressOptions {
  std::vector<std::string> suites{"all"};
  std::vector<std::string> scenes;
  std::string out = "stress-results", backend = "auto", model, solver = "both";
  std::int64_t steps = 0, check_every = 0;
  double dt = 0;  // the long rollouts' and hard cases' time step (0: each scene's own)
  bool quick = false, quiet = false, guard = false;
};

std::string num(double v, const char* f = "%.3g") {
  char b[64];
  std::snprintf(b, sizeof b, f, v);
  return b;
}

// A small open tank (0.7 x 0.25 x 0.6 m at l0 = 0.05 m) with a 0.25 m dam: the quick mode's scene.
Scene small_tank() {
  Scene s;
  s.name = "small_tank";
  s.physics.l0 = 0.05f;
  s.physics.dt = 0.002f;
  s.container.present = true;
  s.container.interior = {{0.025f, 0.025f, 0.025f}, {0.725f, 0.275f, 0.625f}};
  FluidBlock b;
  b.box = {{0.025f, 0.025f, 0.025f}, {0.275f, 0.275f, 0.375f}};
  s.fluid = {b};
  return s;
}

nlohmann::json run_json(const StressRun& r, const StressBounds& b) {
  nlohmann::json checks = nlohmann::json::array();
  for (const StressCheck& c : r.checks)
    checks.push_back({{"step", c.step}, {"time", c.time}, {"fluid", c.fluid}, {"removed", c.removed},
                      {"outside", c.outside}, {"over_top", c.over_top}, {"into_obstacles", c.into_obstacles},
                      {"max_speed", c.max_speed}, {"energy", c.energy},
                      {"interior_density_deviation", c.interior_density_deviation}});
  return {{"scene", r.scene},
          {"solver", r.solver},
          {"dt", r.dt},
          {"steps_planned", r.steps_planned},
          {"steps_done", r.steps_done},
          {"seconds", r.seconds},
          {"stable", r.stable},
          {"failure", r.failure},
          {"fluid_initial", r.fluid_initial},
          {"fluid_final", r.fluid_final},
          {"removed", r.removed},
          {"max_outside", r.max_outside},
          {"max_over_top", r.max_over_top},
          {"contained", r.contained},
          {"into_obstacles", r.into_obstacles},
          {"max_speed", r.max_speed},
          {"energy_growth", r.energy_growth},
          {"energy_checked", r.energy_checked},
          {"max_interior_density_deviation", r.max_interior_density_deviation},
          {"count_conserved", r.count_conserved},
          {"verdict", r.verdict(b)},
          {"checks", checks}};
}

std::string table_header() {
  return "| scene | solver | dt [ms] | steps | fluid (start → end, removed) | through walls | put back from walls | "
         "into obstacles | over the top | max speed [m/s] | energy growth | bulk density dev. (max) | ms/step | result |\n"
         "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
}

std::string table_row(const StressRun& r, const StressBounds& b) {
  const std::string steps = std::to_string(r.steps_done) + (r.steps_done < r.steps_planned ? " of " + std::to_string(r.steps_planned) : "");
  std::string result = r.verdict(b);
  if (!r.stable) result += " (" + r.failure + ")";
  return "| " + r.scene + " | " + r.solver + " | " + num(1e3 * r.dt) + " | " + steps + " | " +
         std::to_string(r.fluid_initial) + " → " + std::to_string(r.fluid_final) + ", " + std::to_string(r.removed) +
         " | " + std::to_string(r.max_outside) + " | " + std::to_string(r.contained) + " | " +
         std::to_string(r.into_obstacles) + " | " + std::to_string(r.max_over_top) + " | " + num(r.max_speed) + " | " +
         (r.energy_checked ? num(r.energy_growth, "%.4f") : std::string("n/a (moving walls)")) + " | " +
         num(r.max_interior_density_deviation, "%.4f") + " | " +
         num(r.steps_done ? 1e3 * r.seconds / static_cast<double>(r.steps_done) : 0.0) + " | " + result + " |\n";
}

void run(const StressOptions& o) {
  for (const std::string& s : o.suites)
    FGN_EXPECTS(s == "all" || s == "long" || s == "dt" || s == "hard", "fgn stress: unknown suite '", s,
                "' (suites: long, dt, hard, all)");
  const auto has = [&](const char* s) {
    for (const std::string& x : o.suites)
      if (x == "all" || x == s) return true;
    return false;
  };
  const Backend backend = resolve_backend(o.backend);
  Context ctx(backend);
  const std::string model_path = o.model.empty() ? std::string(source_dir()) + "/models/fgn_default.h5" : o.model;
  // The report names the shipped model by its repository path (reports are kept in the repository).
  const std::string model_name = o.model.empty() ? "models/fgn_default.h5 (shipped)" : o.model;
  std::optional<nn::FgnModel> model;
  if (o.solver != "mps") {
    FGN_EXPECTS(std::filesystem::exists(model_path), "fgn stress: the FGN model ", model_path, " does not exist");
    model = nn::load_model(model_path);
  }
  std::vector<StressSolver> solvers;
  if (o.solver != "fgn") solvers.push_back({SolverSettings::Type::mps, nullptr, "", o.guard});
  if (o.solver != "mps") solvers.push_back({SolverSettings::Type::fgn, &*model, model_path, o.guard});
  const auto runs_here = [&](const StressSolver& s, const Scene& sc) {
    return s.type == SolverSettings::Type::mps || std::abs(model->l0 - sc.physics.l0) <= 1e-6f * sc.physics.l0;
  };
  const StressBounds bounds;
  std::error_code ec;
  std::filesystem::create_directories(o.out, ec);
  FGN_EXPECTS(!ec, "fgn stress: cannot create the results folder ", o.out, ": ", ec.message());
  nlohmann::json report = {{"format", "fgn-stress"}, {"format_version", 1}, {"created", utc_timestamp()},
                           {"commit", git_commit()}, {"build_type", build_type()}, {"device", device_description(backend)},
                           {"quick", o.quick}, {"bounds", {{"energy_growth", bounds.energy_growth},
                                                           {"interior_density_deviation", bounds.interior_density_deviation}}}};
  std::string md = "# fgn stress\n\n- device: " + device_description(backend) + "\n- commit " + git_commit() + ", " +
                   build_type() + " build, " + utc_timestamp() + "\n- model (FGN): " + model_name +
                   "\n- pass: stable (no non-finite value, no particle faster than solver.max_speed), no fluid particle "
                   "beyond a container wall (more than l0/2 outside its interior) that had not been above the walls' top of an "
                   "open container (those splashed over the walls: 'over the top', tracked every step, not a failure; "
                   "those the solvers found inside a wall's layers and put back on its face: 'put back from walls', "
                   "counted over all steps, not a failure), no fluid particle into a static obstacle's wall (its path over a "
                   "step meets the obstacle shrunk by l0/2, a plate thinner than l0 collapsed to its mid-plane; tracked "
                   "every step; meshes and moving obstacles not checked: 'into obstacles'), "
                   "fluid + removed = initial fluid + emitted, "
                   "energy growth ≤ " + num(bounds.energy_growth) + " (fluid energy per unit mass Σ(½|u|² − g·x) above "
                   "its start, as a fraction of N |g| h̄, h̄ the mean initial height above the floor; compared while "
                   "no particle has been removed or let in), bulk density deviation ≤ " + num(bounds.interior_density_deviation) +
                   " (mean |n/n0 − 1| over fluid with n ≥ β n0, every check)\n\n";
  const auto save = [&] {
    write_file_atomically(std::filesystem::path(o.out) / "stress.json", report.dump(1) + "\n");
    write_file_atomically(std::filesystem::path(o.out) / "stress.md", md);
  };
  const auto log = [&](const std::string& s) {
    if (!o.quiet) std::fprintf(stderr, "fgn stress: %s\n", s.c_str());
  };

  if (has("long")) {
    std::vector<Scene> scenes;
    if (!o.scenes.empty()) {
      for (const std::string& p : o.scenes) scenes.push_back(load_scene(p));
    } else if (o.quick) {
      scenes.push_back(small_tank());
    } else {
      for (const char* f : {"dam_collapse_4k", "dam_collapse_30k", "water_fall_25k", "hydrostatic_tank",
                            "reference_dam_col_4k", "reference_water_box", "bunny_obstacle", "viscous_bunnies",
                            "moving_container", "sloshing_tank"})
        scenes.push_back(load_scene(std::string(source_dir()) + "/scenes/" + f + ".json"));
    }
    const std::int64_t steps = o.steps > 0 ? o.steps : (o.quick ? 100 : 10000);
    const std::int64_t every = o.check_every > 0 ? o.check_every : (o.quick ? 25 : 100);
    md += "## Long rollouts (" + std::to_string(steps) + " steps, checked every " + std::to_string(every) + ")\n\n" + table_header();
    report["long"] = nlohmann::json::array();
    if (o.dt > 0)
      for (Scene& sc : scenes) sc.physics.dt = static_cast<float>(o.dt);
    for (const Scene& sc : scenes)
      for (const StressSolver& s : solvers) {
        if (!runs_here(s, sc)) {
          md += "| " + sc.name + " | FGN | | | | | | | | | | not run: the model is for l0 = " + num(model->l0) + " m |\n";
          continue;
        }
        log("long rollout, " + sc.name + ", " + (s.type == SolverSettings::Type::fgn ? "FGN" : "MPS"));
        const StressRun r = stress_rollout(ctx, sc, s, steps, every);
        md += table_row(r, bounds);
        report["long"].push_back(run_json(r, bounds));
        save();
      }
    md += "\n";
  }
  if (has("dt")) {
    const Scene sc = o.quick ? small_tank() : load_scene(std::string(source_dir()) + "/scenes/dam_collapse_4k.json");
    const std::vector<double> dts = o.quick ? std::vector<double>{0.002, 0.008}
                                            : std::vector<double>{0.001, 0.002, 0.003, 0.004, 0.005, 0.006, 0.008, 0.010, 0.012, 0.016};
    const double sim_time = o.quick ? 0.1 : 1.0;
    md += "## Time-step sweep (" + sc.name + ", " + num(sim_time) + " s of simulated time per dt)\n\n" + table_header();
    report["dt"] = nlohmann::json::array();
    std::string largest;
    for (const StressSolver& s : solvers) {
      if (!runs_here(s, sc)) continue;
      log(std::string("time-step sweep, ") + (s.type == SolverSettings::Type::fgn ? "FGN" : "MPS"));
      double best = 0;
      bool all_below = true;
      for (const DtSweepRow& row : dt_sweep(ctx, sc, s, dts, sim_time)) {
        md += table_row(row.run, bounds);
        report["dt"].push_back(run_json(row.run, bounds));
        if (row.run.passed(bounds) && all_below) best = row.dt;
        else all_below = false;
        save();
      }
      largest += std::string("- ") + (s.type == SolverSettings::Type::fgn ? "FGN" : "MPS") +
                 ": largest dt with it and every smaller dt passing: " + (best > 0 ? num(1e3 * best) + " ms" : "none") + "\n";
    }
    md += "\n" + largest + "\n";
  }
  if (has("hard")) {
    Scene base = o.quick ? small_tank() : load_scene(std::string(source_dir()) + "/scenes/dam_collapse_4k.json");
    if (o.dt > 0) base.physics.dt = static_cast<float>(o.dt);
    const std::int64_t steps = o.steps > 0 ? o.steps : (o.quick ? 30 : 500);
    md += "## Hard cases (" + std::to_string(steps) + " steps each, built in " + base.name + "'s container)\n\n";
    report["hard"] = nlohmann::json::array();
    std::string rows;
    for (const HardCase& h : hard_cases(base, o.quick))
      for (const StressSolver& s : solvers) {
        if (!runs_here(s, h.scene)) continue;
        log("hard case " + h.name + ", " + (s.type == SolverSettings::Type::fgn ? "FGN" : "MPS"));
        StressRun r;
        try {
          r = stress_rollout(ctx, h.scene, s, steps, std::max<std::int64_t>(1, steps / 10));
        } catch (const Error& e) {
          // A scene the solver refuses up front is a result too (a clear error, not a crash).
          r.scene = h.scene.name;
          r.solver = s.type == SolverSettings::Type::fgn ? "FGN" : "MPS";
          r.stable = false;
          r.failure = std::string("refused: ") + e.what();
        }
        rows += table_row(r, bounds);
        nlohmann::json j = run_json(r, bounds);
        j["case"] = h.name;
        j["what"] = h.what;
        report["hard"].push_back(j);
        save();
      }
    md += "| case | what |\n|---|---|\n";
    for (const HardCase& h : hard_cases(base, o.quick)) md += "| " + h.name + " | " + h.what + " |\n";
    md += "\n" + table_header() + rows + "\n";
  }
  save();
  if (!o.quiet) std::cout << md;
}

}  // namespace

void add_stress_command(CLI::App& app) {
  auto o = std::make_shared<StressOptions>();
  auto* cmd = app.add_subcommand(
      "stress", "Stress tests: long rollouts (long), the time-step sweep (dt), hard cases (hard); writes stress.md and stress.json");
  cmd->add_option("suites", o->suites, "long, dt, hard or all")->capture_default_str();
  cmd->add_option("--scenes", o->scenes, "Scenes of the long rollouts (default: the shipped scenes at l0 = 0.05 m up to 30k fluid)")
      ->delimiter(',')
      ->check(CLI::ExistingFile);
  cmd->add_option("--solver", o->solver, "mps, fgn or both")->check(CLI::IsMember({"mps", "fgn", "both"}))->capture_default_str();
  cmd->add_option("--model", o->model, "FGN model (default: models/fgn_default.h5)");
  cmd->add_option("--backend", o->backend, "auto (GPU when present), cpu or cuda")
      ->check(CLI::IsMember({"auto", "cpu", "cuda"}))
      ->capture_default_str();
  cmd->add_option("--steps", o->steps, "Steps per long rollout (default 10000) or hard case (default 500)")->check(CLI::PositiveNumber);
  cmd->add_option("--check-every", o->check_every, "Steps between checks of a long rollout (default 100)")->check(CLI::PositiveNumber);
  cmd->add_option("--dt", o->dt, "Time step (s) of the long rollouts and the hard cases (default: each scene's own)")
      ->check(CLI::PositiveNumber);
  cmd->add_flag("--guard", o->guard, "Guard mode: slow runaway particles instead of stopping");
  cmd->add_flag("--quick", o->quick, "A small tank, few steps (tests the command)");
  cmd->add_option("-o,--out", o->out, "Results folder")->capture_default_str();
  cmd->add_flag("-q,--quiet", o->quiet, "No progress lines or report on the terminal");
  cmd->callback([o] { run(*o); });
}

}  // namespace fgn::cli
