// `fgn render RUN.h5`: PNG pictures of frames of a trajectory, and with --video an MP4 of them.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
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
  std::string video;  // MP4 of the frames (ffmpeg)
  double fps = 30;
};

std::vector<float> field_values(const TrajectoryFrame& f, ColourField field) {
  std::vector<float> values(f.size());
  for (std::size_t i = 0; i < f.size(); ++i) {
    switch (field) {
      case ColourField::speed: values[i] = norm(f.velocity[i]); break;
      case ColourField::pressure: values[i] = f.pressure[i]; break;
      case ColourField::density: values[i] = f.number_density[i]; break;
    }
  }
  return values;
}

// The top of a frame's default colour range: the 99th percentile of its values.
double field_range_top(const TrajectoryFrame& f, ColourField field) {
  std::vector<float> v = field_values(f, field);
  if (v.empty()) return 0;
  const std::size_t k = static_cast<std::size_t>(0.99 * static_cast<double>(v.size() - 1));
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(k), v.end());
  return std::isfinite(v[k]) ? v[k] : 0;
}

std::string shell_quoted(const std::string& s) {
  std::string q = "'";
  for (char ch : s) q += ch == '\'' ? std::string("'\\''") : std::string(1, ch);
  return q + "'";
}

// H.264 MP4 of the pictures in order (ffmpeg's concat list, each shown 1/fps s), written to a
// temporary name and renamed into place.
void write_video(const std::vector<std::string>& pictures, double fps, const std::string& out) {
  FGN_EXPECTS(fps > 0 && fps <= 240, "--fps must lie in (0, 240], got ", fps);
  const std::string list = out + ".frames.txt";
  {
    std::ofstream f(list);
    FGN_EXPECTS(static_cast<bool>(f), "cannot write ", list);
    f << "ffconcat version 1.0\n";
    for (const std::string& p : pictures) {
      f << "file " << shell_quoted(std::filesystem::absolute(p).string()) << "\nduration " << 1.0 / fps << "\n";
    }
    // The concat demuxer takes the last duration only when the last file is listed once more.
    f << "file " << shell_quoted(std::filesystem::absolute(pictures.back()).string()) << "\n";
  }
  const std::string tmp = out + ".tmp.mp4";
  const std::string cmd = "ffmpeg -y -loglevel error -f concat -safe 0 -i " + shell_quoted(list) +
                          " -vf 'pad=ceil(iw/2)*2:ceil(ih/2)*2' -c:v libx264 -pix_fmt yuv420p -r " +
                          std::to_string(fps) + " " + shell_quoted(tmp);
  const int rc = std::system(cmd.c_str());
  std::filesystem::remove(list);
  FGN_EXPECTS(rc == 0, "ffmpeg failed (status ", rc, ") writing ", out);
  std::error_code ec;
  std::filesystem::rename(tmp, out, ec);
  FGN_EXPECTS(!ec, "cannot rename ", tmp, " to ", out, " (", ec.message(), ")");
  std::printf("%s\n", out.c_str());
}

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
  if (!c.video.empty()) {
    FGN_EXPECTS(std::system("command -v ffmpeg > /dev/null 2>&1") == 0,
                "--video needs ffmpeg, which is not installed (Debian: apt-get install ffmpeg)");
    // One colour range for every frame of a video, so that colours do not flicker between frames.
    if (c.range.empty()) {
      double hi = 0;
      for (std::size_t k : frames) hi = std::max(hi, field_range_top(run.read_frame(k), o.field));
      o.range_lo = 0;
      o.range_hi = hi > 0 ? hi : 1;
    }
  }
  const HostParticles boundary = run.boundary();
  // A moving boundary: one camera for every frame, on the region the boundary covers in them, so
  // that the motion shows.
  if (run.moving_boundary() && !o.camera && boundary.size() > 0) {
    Aabb box;
    boundary.bounds(box.min, box.max);
    for (std::size_t k : frames) {
      Vec3 lo, hi;
      run.boundary_at(k).bounds(lo, hi);
      box.min = {std::min(box.min.x, lo.x), std::min(box.min.y, lo.y), std::min(box.min.z, lo.z)};
      box.max = {std::max(box.max.x, hi.x), std::max(box.max.y, hi.y), std::max(box.max.z, hi.z)};
    }
    o.camera = default_camera(box, static_cast<double>(o.width) / o.height);
  }
  const float l0 = static_cast<float>(run.metadata().l0);
  const std::string prefix = c.prefix.empty() ? std::filesystem::path(c.run).stem().string() : c.prefix;
  std::error_code ec;
  std::filesystem::create_directories(c.out_dir, ec);
  FGN_EXPECTS(!ec, "--out ", c.out_dir, ": cannot create the folder (", ec.message(), ")");
  std::vector<std::string> written;
  for (std::size_t k : frames) {
    const TrajectoryFrame f = run.read_frame(k);
    const std::vector<float> values = field_values(f, o.field);
    char title[160];
    std::snprintf(title, sizeof title, "%s (%s)  t = %.3f s  %zu fluid", run.metadata().scene.c_str(),
                  run.metadata().solver.c_str(), f.time, f.size());
    o.title = title;
    // A moving boundary where this frame (already read) has it.
    HostParticles moved;
    if (!f.boundary_position.empty()) {
      moved = boundary;
      moved.position = f.boundary_position;
    }
    const Image img = render_particles(f.position, values, f.boundary_position.empty() ? boundary : moved, l0, o);
    char name[64];
    std::snprintf(name, sizeof name, "_%05zu.png", k);
    const std::string path = c.out_dir + "/" + prefix + name;
    write_png(path, img);
    std::printf("%s\n", path.c_str());
    written.push_back(path);
  }
  if (!c.video.empty()) write_video(written, c.fps, c.video);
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
  cmd->add_option("--video", c->video,
                  "Also write an MP4 of the pictures (needs ffmpeg; one colour range for all frames unless --range)");
  cmd->add_option("--fps", c->fps, "Frames per second of the video")->capture_default_str();
  cmd->callback([c] { run_render(*c); });
}

}  // namespace fgn::cli
