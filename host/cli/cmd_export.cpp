// `fgn export ply RUN.h5` (PLY point clouds of frames) and `fgn export gauges RUN.h5` (CSV time series
// of gauges), for tools outside this project.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "atomic_file.hpp"
#include "cli/commands.hpp"
#include "cli/frame_selection.hpp"
#include "fgn/error.hpp"
#include "fgn/export.hpp"
#include "fgn/trajectory.hpp"

namespace fgn::cli {
namespace {

struct ExportCommand {
  std::string run, out, prefix;
  std::vector<long long> frames;
  long long every = 0;
  bool boundary = false;
  std::vector<std::string> gauges;
};

void run_export_ply(const ExportCommand& c) {
  const TrajectoryReader run(c.run);
  const std::vector<std::size_t> frames = select_frames(c.run, run.num_frames(), c.frames, c.every, true);
  const std::string dir = c.out.empty() ? "." : c.out;
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  FGN_EXPECTS(!ec, "--out ", dir, ": cannot create the folder (", ec.message(), ")");
  const std::string prefix = c.prefix.empty() ? std::filesystem::path(c.run).stem().string() : c.prefix;
  // A static boundary once; a moving one with every frame.
  if (c.boundary && !run.moving_boundary()) {
    const std::string path = dir + "/" + prefix + "_boundary.ply";
    write_ply_boundary(path, run.boundary());
    std::printf("%s\n", path.c_str());
  }
  for (std::size_t k : frames) {
    char name[40];
    std::snprintf(name, sizeof name, "_%05zu.ply", k);
    const std::string path = dir + "/" + prefix + name;
    write_ply_frame(path, run.read_frame(k));
    std::printf("%s\n", path.c_str());
    if (c.boundary && run.moving_boundary()) {
      std::snprintf(name, sizeof name, "_boundary_%05zu.ply", k);
      const std::string bpath = dir + "/" + prefix + name;
      write_ply_boundary(bpath, run.boundary_at(k));
      std::printf("%s\n", bpath.c_str());
    }
  }
}

void run_export_gauges(const ExportCommand& c) {
  FGN_EXPECTS(!c.gauges.empty(), "fgn export gauges: name at least one --gauge (height:X,Y, pressure:X,Y,Z, front:+x)");
  std::vector<Gauge> gauges;
  for (const std::string& g : c.gauges) gauges.push_back(parse_gauge(g));
  const TrajectoryReader run(c.run);
  const std::vector<std::size_t> frames = select_frames(c.run, run.num_frames(), c.frames, c.every, true);
  const double l0 = run.metadata().l0;
  std::string csv = "# gauges of " + c.run + " (fgn export gauges; m and Pa, nan where a gauge sees no fluid)\nstep,time";
  for (const Gauge& g : gauges) csv += ",\"" + g.name + "\"";
  csv += "\n";
  for (std::size_t k : frames) {
    const TrajectoryFrame f = run.read_frame(k);
    char line[64];
    std::snprintf(line, sizeof line, "%lld,%.6f", static_cast<long long>(f.step), f.time);
    csv += line;
    for (double v : gauge_values(gauges, f, l0)) {
      std::snprintf(line, sizeof line, std::isnan(v) ? ",nan" : ",%.7g", v);
      csv += line;
    }
    csv += "\n";
  }
  const std::string out = c.out.empty() ? std::filesystem::path(c.run).stem().string() + "_gauges.csv" : c.out;
  write_file_atomically(out, csv);
  std::printf("%s\n", out.c_str());
}

void add_frame_options(CLI::App* cmd, ExportCommand& c) {
  cmd->add_option("run", c.run, "Trajectory (HDF5)")->required()->check(CLI::ExistingFile);
  cmd->add_option("--frames", c.frames, "Frame numbers (negative counts from the end; default: every frame)")
      ->delimiter(',');
  cmd->add_option("--every", c.every, "Every N-th frame")->check(CLI::PositiveNumber);
}

}  // namespace

void add_export_command(CLI::App& app) {
  auto c = std::make_shared<ExportCommand>();
  auto* cmd = app.add_subcommand("export", "Export trajectories for other tools (PLY point clouds, CSV gauges)");
  cmd->require_subcommand(1);
  auto* ply = cmd->add_subcommand("ply", "One binary PLY point cloud per frame: x y z vx vy vz pressure number_density id");
  add_frame_options(ply, *c);
  ply->add_option("-o,--out", c->out, "Folder for the files (default: the working directory)");
  ply->add_option("--prefix", c->prefix, "File name prefix (default: the trajectory's name)");
  ply->add_flag("--boundary", c->boundary, "Also write the wall and dummy particles (<prefix>_boundary.ply; a moving boundary with every frame, <prefix>_boundary_NNNNN.ply)");
  ply->callback([c] { run_export_ply(*c); });
  auto* gauges = cmd->add_subcommand("gauges", "CSV time series of gauges, one row per frame");
  add_frame_options(gauges, *c);
  gauges->add_option("--gauge", c->gauges,
                     "height:X,Y (free-surface height), pressure:X,Y,Z (probe) or front:+x (leading edge along an "
                     "axis); repeat for more")
      ->expected(1)
      ->multi_option_policy(CLI::MultiOptionPolicy::TakeAll);
  gauges->add_option("-o,--out", c->out, "CSV file (default: <run>_gauges.csv)");
  gauges->callback([c] { run_export_gauges(*c); });
}

}  // namespace fgn::cli
