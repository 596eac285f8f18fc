// `fgn render RUN.h5`: PNG pictures of frames of a trajectory.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "cli/commands.hpp"
#include "cli/frame_selection.hpp"
#include "fgn/error.hpp"
#include "fgn/render.hpp"
#include "fgn/trajectory.hpp"

namespace fgn::cli {
namespace {

struct RenderCommand {
  std::string run, out_dir = ".", field = "speed", prefix;
  std::vector<long long> frames;
  long long every = 0;
  int width = 1280, height = 720;
  std::vector<double> range, eye, target;
  bool no_walls = false;
};

void run_render(const RenderCommand& c) {
  const TrajectoryReader run(c.run);
  const std::vector<std::size_t> frames = select_frames(c.run, run.num_frames(), c.frames, c.every, false);
  RenderOptions o;
  o.width = c.width;
  o.height = c.height;
  o.field = parse_colour_field(c.field);
  o.show_walls = !c.no_walls;
  if (!c.range.empty()) {
    FGN_EXPECTS(c.range.size() == 2 && c.range[1] > c.range[0], "--range needs LO,HI with LO < HI");
    o.range_lo = c.range[0];
    o.range_hi = c.range[1];
  }
  if (!c.eye.empty() || !c.target.empty()) {
    FGN_EXPECTS(c.eye.size() == 3 && c.target.size() == 3, "--eye and --target need x,y,z each (both)");
    Camera cam;
    cam.eye = {static_cast<float>(c.eye[0]), static_cast<float>(c.eye[1]), static_cast<float>(c.eye[2])};
    cam.target = {static_cast<float>(c.target[0]), static_cast<float>(c.target[1]), static_cast<float>(c.target[2])};
    o.camera = cam;
  }
  const HostParticles boundary = run.boundary();
  const float l0 = static_cast<float>(run.metadata().l0);
  const std::string prefix = c.prefix.empty() ? std::filesystem::path(c.run).stem().string() : c.prefix;
  std::error_code ec;
  std::filesystem::create_directories(c.out_dir, ec);
  FGN_EXPECTS(!ec, "--out ", c.out_dir, ": cannot create the folder (", ec.message(), ")");
  for (std::size_t k : frames) {
    const TrajectoryFrame f = run.read_frame(k);
    std::vector<float> values(f.size());
    for (std::size_t i = 0; i < f.size(); ++i) {
      switch (o.field) {
        case ColourField::speed: values[i] = norm(f.velocity[i]); break;
        case ColourField::pressure: values[i] = f.pressure[i]; break;
        case ColourField::density: values[i] = f.number_density[i]; break;
      }
    }
    char title[160];
    std::snprintf(title, sizeof title, "%s (%s)  t = %.3f s  %zu fluid", run.metadata().scene.c_str(),
                  run.metadata().solver.c_str(), f.time, f.size());
    o.title = title;
    const Image img = render_particles(f.position, values, boundary, l0, o);
    char name[64];
    std::snprintf(name, sizeof name, "_%05zu.png", k);
    const std::string path = c.out_dir + "/" + prefix + name;
    write_png(path, img);
    std::printf("%s\n", path.c_str());
  }
}

}  // namespace

void add_render_command(CLI::App& app) {
  auto c = std::make_shared<RenderCommand>();
  auto* cmd = app.add_subcommand("render", "Write PNG pictures of trajectory frames");
  cmd->add_option("run", c->run, "Trajectory (HDF5)")->required()->check(CLI::ExistingFile);
  cmd->add_option("--frames", c->frames, "Frame numbers (negative counts from the end; default: the last)")
      ->delimiter(',');
  cmd->add_option("--every", c->every, "Every N-th frame")->check(CLI::PositiveNumber);
  cmd->add_option("--field", c->field, "Colour by speed, pressure or density")
      ->check(CLI::IsMember({"speed", "pressure", "density"}))
      ->capture_default_str();
  cmd->add_option("--range", c->range, "Colour range LO,HI (default: 0 to the 99th percentile)")->delimiter(',');
  cmd->add_option("--eye", c->eye, "Camera position x,y,z (m)")->delimiter(',');
  cmd->add_option("--target", c->target, "Point the camera looks at x,y,z (m)")->delimiter(',');
  cmd->add_option("--width", c->width, "Image width")->capture_default_str();
  cmd->add_option("--height", c->height, "Image height")->capture_default_str();
  cmd->add_option("--out", c->out_dir, "Folder for the pictures")->capture_default_str();
  cmd->add_option("--prefix", c->prefix, "File name prefix (default: the trajectory's name)");
  cmd->add_flag("--no-walls", c->no_walls, "Do not draw wall particles");
  cmd->callback([c] { run_render(*c); });
}

}  // namespace fgn::cli
