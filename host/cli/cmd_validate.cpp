// `fgn validate dam-break RUN.h5 --scene SCENE`: the simulated surge front and column height against
// the experiments in validation/data, as CSV, a Markdown report and a plot.
#include <cmath>
#include <cstdio>
#include <fstream>
#include <memory>
#include <string>

#include "cli/commands.hpp"
#include "fgn/build_info.hpp"
#include "fgn/error.hpp"
#include "fgn/plot.hpp"
#include "fgn/scene.hpp"
#include "fgn/trajectory.hpp"
#include "fgn/validation.hpp"

namespace fgn::cli {
namespace {

struct ValidateOptions {
  std::string run, scene, data_dir, out_dir = ".";
  double front_limit = 3.3;
  double max_rms = 0.15;
};

DamBreakGeometry geometry_of(const Scene& scene) {
  FGN_EXPECTS(scene.container.present, scene.source, ": a dam-break scene needs a container");
  FGN_EXPECTS(!scene.fluid.empty() && scene.fluid[0].shape == FluidBlock::Shape::box, scene.source,
              ": a dam-break scene's first fluid block must be a box (the column)");
  const Aabb& col = scene.fluid[0].box;
  DamBreakGeometry g;
  g.a = col.max.x - col.min.x;
  g.height_ratio = (col.max.z - col.min.z) / g.a;
  g.back_wall_x = scene.container.interior.min.x;
  g.floor_z = scene.container.interior.min.z;
  g.l0 = scene.physics.l0;
  g.g = std::abs(scene.physics.gravity.z);
  return g;
}

int run_validate(const ValidateOptions& o) {
  const Scene scene = load_scene(o.scene);
  const DamBreakGeometry geo = geometry_of(scene);
  const TrajectoryReader run(o.run);
  const DamBreakSeries s = dam_break_series(run, geo);
  const std::string data_dir = o.data_dir.empty() ? std::string(source_dir()) + "/validation/data" : o.data_dir;
  const auto curves = compare_dam_break(s, geo, data_dir, o.front_limit);
  FGN_EXPECTS(!curves.empty(), "no experimental data files found in ", data_dir);

  const std::string series_csv = o.out_dir + "/dam_break_series.csv";
  {
    std::ofstream out(series_csv);
    FGN_EXPECTS(out.good(), "cannot write ", series_csv);
    out << "t_s,T,Z,tau,H\n";
    for (std::size_t k = 0; k < s.t.size(); ++k)
      out << s.t[k] << "," << s.t[k] * std::sqrt(2 * geo.g / geo.a) << "," << (s.front[k] - geo.back_wall_x) / geo.a
          << "," << s.t[k] * std::sqrt(geo.g / geo.a) << "," << (s.height[k] - geo.floor_z) / (geo.height_ratio * geo.a)
          << "\n";
  }
  const std::string points_csv = o.out_dir + "/dam_break_points.csv";
  {
    std::ofstream out(points_csv);
    FGN_EXPECTS(out.good(), "cannot write ", points_csv);
    out << "dataset,x,data,simulation,difference\n";
    for (const auto& c : curves)
      for (std::size_t i = 0; i < c.x.size(); ++i)
        out << '"' << c.name << "\"," << c.x[i] << "," << c.y_data[i] << "," << c.y_sim[i] << ","
            << c.y_sim[i] - c.y_data[i] << "\n";
  }

  // Plots: surge front and column height, simulation as a line and experiments as markers.
  Plot front("Dam break: surge front (" + scene.name + ")");
  front.set_x_label("T = t sqrt(2g/a)");
  front.set_y_label("Z = x/a");
  Plot column("Dam break: residual column height (" + scene.name + ")");
  column.set_x_label("tau = t sqrt(g/a)");
  column.set_y_label("H = eta/(2a)");
  std::vector<double> T, Z, tau, H;
  for (std::size_t k = 0; k < s.t.size(); ++k) {
    T.push_back(s.t[k] * std::sqrt(2 * geo.g / geo.a));
    Z.push_back((s.front[k] - geo.back_wall_x) / geo.a);
    tau.push_back(s.t[k] * std::sqrt(geo.g / geo.a));
    H.push_back((s.height[k] - geo.floor_z) / (geo.height_ratio * geo.a));
  }
  front.set_legend(LegendPosition::top_left);
  column.set_legend(LegendPosition::top_right);
  // Show the experiments over the simulated time only (the data run on to T = 9).
  if (!T.empty() && T.back() > 0) front.set_x_range(0.0, 1.05 * T.back());
  if (!tau.empty() && tau.back() > 0) column.set_x_range(0.0, 1.05 * tau.back());
  front.add_line("MPS (this run)", T, Z);
  column.add_line("MPS (this run)", tau, H);
  const Marker markers[] = {Marker::circle, Marker::square, Marker::triangle, Marker::cross};
  int m = 0;
  for (const auto& c : curves) {
    Plot& p = c.x_label.rfind("T", 0) == 0 ? front : column;
    p.add_points(c.name, c.x, c.y_data, markers[m++ % 4]);
  }
  front.save(o.out_dir + "/dam_break_front.png", 900, 600);
  column.save(o.out_dir + "/dam_break_column.png", 900, 600);

  bool pass = true;
  std::printf("| data | quantity | points used | RMS error |\n|---|---|---|---|\n");
  for (const auto& c : curves) {
    std::printf("| %s | %s vs %s%s | %zu | %.3f |\n", c.name.c_str(), c.y_label.c_str(), c.x_label.c_str(),
                std::isfinite(c.x_limit) ? (" (<= " + std::to_string(c.x_limit).substr(0, 3) + ")").c_str() : "",
                c.points_used, c.rms);
    if (c.x_label.rfind("T", 0) == 0 && c.name.find("Table 2") != std::string::npos && !(c.rms <= o.max_rms)) pass = false;
  }
  std::printf("\nwrote %s, %s, %s/dam_break_front.png, %s/dam_break_column.png\n", series_csv.c_str(),
              points_csv.c_str(), o.out_dir.c_str(), o.out_dir.c_str());
  std::printf("surge front against Martin & Moyce Table 2 (T <= %.1f): %s (limit RMS %.2f)\n", o.front_limit,
              pass ? "PASS" : "FAIL", o.max_rms);
  return pass ? 0 : 1;
}

}  // namespace

void add_validate_command(CLI::App& app) {
  auto* cmd = app.add_subcommand("validate", "Compare a run with experimental data");
  cmd->require_subcommand(1);
  auto o = std::make_shared<ValidateOptions>();
  auto* dam = cmd->add_subcommand("dam-break", "2D dam break against Martin & Moyce 1952 and Koshizuka & Oka 1996");
  dam->add_option("run", o->run, "Trajectory of the run (HDF5)")->required()->check(CLI::ExistingFile);
  dam->add_option("--scene", o->scene, "Scene the run was made from (gives a, the back wall and the floor)")
      ->required()
      ->check(CLI::ExistingFile);
  dam->add_option("--data", o->data_dir, "Folder of the experimental CSV files (default: validation/data)");
  dam->add_option("--out", o->out_dir, "Folder for the CSV files and plots")->capture_default_str();
  dam->add_option("--front-limit", o->front_limit, "Largest T of the surge-front comparison")->capture_default_str();
  dam->add_option("--max-rms", o->max_rms, "Pass/fail limit of the RMS error in Z")->capture_default_str();
  dam->callback([o] {
    const int rc = run_validate(*o);
    if (rc != 0) throw CLI::RuntimeError(rc);
  });
}

}  // namespace fgn::cli
