// fgn bench: runs benchmark suites (bench/harness/harness.hpp) and writes a results folder:
// results.json (machine, build, options and every suite's rows), results.md (the tables) and the
// suites' plots.
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "atomic_file.hpp"
#include "cli/commands.hpp"
#include "fgn/backend.hpp"
#include "fgn/build_info.hpp"
#include "fgn/error.hpp"
#include "harness/harness.hpp"

namespace fgn::cli {
namespace {

struct BenchOptions {
  std::vector<std::string> suites{"all"};
  std::string out = "bench-results", backend = "auto", model;
  bool quick = false, quiet = false;
  int steps = 0, warmup = 0, placements = 0;
  std::size_t max_fluid = 0;
  std::uint64_t seed = 1;
};

void run(const BenchOptions& o) {
  FGN_EXPECTS(optimised_build() || o.quick, "fgn bench: this is a ", build_type(),
              " build; its timings are not a benchmark (build with -DCMAKE_BUILD_TYPE=Release, or pass --quick to "
              "test the harness only)");
  std::vector<const bench::SuiteEntry*> chosen;
  for (const std::string& name : o.suites) {
    if (name == "all") {
      for (const auto& s : bench::suites()) chosen.push_back(&s);
      continue;
    }
    const bench::SuiteEntry* found = nullptr;
    for (const auto& s : bench::suites())
      if (name == s.name) found = &s;
    std::string known;
    for (const auto& s : bench::suites()) known += std::string(known.empty() ? "" : ", ") + s.name;
    FGN_EXPECTS(found != nullptr, "fgn bench: unknown suite '", name, "' (suites: ", known, ", all)");
    chosen.push_back(found);
  }
  bench::Options opt;
  opt.backend = resolve_backend(o.backend);
  opt.quick = o.quick;
  opt.model = o.model;
  opt.steps = o.steps;
  opt.warmup = o.warmup;
  opt.placements = o.placements;
  opt.max_fluid = o.max_fluid;
  opt.seed = o.seed;
  opt.out_dir = o.out;
  opt.verbose = !o.quiet;
  if (!o.model.empty()) FGN_EXPECTS(std::filesystem::exists(o.model), "fgn bench: --model ", o.model, " does not exist");
  std::error_code ec;
  std::filesystem::create_directories(o.out, ec);
  FGN_EXPECTS(!ec, "fgn bench: cannot create the results folder ", o.out, ": ", ec.message());

  const std::string device = device_description(opt.backend);
  nlohmann::json report = {{"format", "fgn-bench"},
                           {"format_version", 1},
                           {"created", utc_timestamp()},
                           {"commit", git_commit()},
                           {"build_type", build_type()},
                           {"backend", to_string(opt.backend)},
                           {"device", device},
                           {"quick", o.quick},
                           {"suites", nlohmann::json::object()}};
  std::string md = "# fgn bench results\n\n- device: " + device + " (backend " + to_string(opt.backend) +
                   ")\n- commit " + git_commit() + ", " + build_type() + " build, " + utc_timestamp() + "\n" +
                   (o.quick ? "- quick mode: small sizes and few steps; this checks the harness, it is not a benchmark\n" : "") +
                   "\n";
  // Each finished suite is written at once, so an interrupted run keeps the suites that completed.
  for (const bench::SuiteEntry* s : chosen) {
    if (!o.quiet) std::fprintf(stderr, "fgn bench: suite %s (%s)\n", s->name, s->summary);
    const bench::SuiteResult r = s->run(opt);
    report["suites"][r.name] = r.data;
    report["suites"][r.name]["plots"] = r.plots;
    md += "## " + r.name + "\n\n";
    for (const auto& t : r.tables) md += t.markdown() + "\n";
    for (const auto& p : r.plots) md += "![" + r.name + "](" + p + ")\n\n";
    write_file_atomically(std::filesystem::path(o.out) / "results.json", report.dump(2) + "\n");
    write_file_atomically(std::filesystem::path(o.out) / "results.md", md);
    if (!o.quiet) {
      for (const auto& t : r.tables) std::cout << t.markdown() << "\n";
      std::cout.flush();
    }
  }
  if (!o.quiet) std::cout << "wrote " << (std::filesystem::path(o.out) / "results.md").string() << " and results.json\n";
}

}  // namespace

void add_bench_command(CLI::App& app) {
  auto o = std::make_shared<BenchOptions>();
  std::string names;
  for (const auto& s : bench::suites()) names += std::string("\n  ") + s.name + ": " + s.summary;
  auto* cmd = app.add_subcommand("bench", "Run benchmark suites and write a results folder (JSON, Markdown, PNG)." +
                                              std::string("\nSuites:") + names);
  cmd->add_option("suites", o->suites, "Suites to run, or all")->capture_default_str();
  cmd->add_option("-o,--out", o->out, "Results folder")->capture_default_str();
  cmd->add_option("--backend", o->backend, "auto (GPU when present), cpu or cuda")
      ->check(CLI::IsMember({"auto", "cpu", "cuda"}))
      ->capture_default_str();
  cmd->add_option("--model", o->model, "FGN model (default: models/fgn_default.h5)");
  cmd->add_flag("--quick", o->quick, "Small sizes and few steps (tests the harness; not a benchmark)");
  cmd->add_option("--steps", o->steps, "Timed steps per measurement (default: per suite)")->check(CLI::PositiveNumber);
  cmd->add_option("--warmup", o->warmup, "Warm-up steps per measurement (default: per suite)")->check(CLI::NonNegativeNumber);
  cmd->add_option("--placements", o->placements, "Scaling: random placements per size (default 5)")->check(CLI::PositiveNumber);
  cmd->add_option("--max-fluid", o->max_fluid, "Scaling: largest fluid particle count (default: as memory and time allow)");
  cmd->add_option("--seed", o->seed, "Seed of the random placements")->capture_default_str();
  cmd->add_flag("-q,--quiet", o->quiet, "No progress lines or tables on the terminal");
  cmd->callback([o] { run(*o); });
}

}  // namespace fgn::cli
