// `fgn eval`: the metrics of DESIGN.md §6.
//   fgn eval rollout RUN.h5 --reference MPS.h5 --scene SCENE   per-frame density deviation, divergence
//        and Chamfer distance of a rollout against the ground truth (CSV, Markdown summary, plots);
//   fgn eval nets --model MODEL --data DATA.h5                 each network's errors on held-out frames
//        (paper Table 2: advection normalised MAE, pressure relative tolerance, collision error);
//   fgn eval steps --model MODEL --data DATA.h5                one- and two-step position error of
//        FGN started from ground-truth states (paper Table 4), on datasets recorded every step.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>
#include <unordered_map>
#include <vector>

#include "cli/commands.hpp"
#include "cli/output_file.hpp"
#include "cli/progress.hpp"
#include "fgn/backend.hpp"
#include "fgn/context.hpp"
#include "fgn/dataset.hpp"
#include "fgn/error.hpp"
#include "fgn/evaluation.hpp"
#include "fgn/fgn_solver.hpp"
#include "fgn/mps_constants.hpp"
#include "fgn/nn/model.hpp"
#include "fgn/plot.hpp"
#include "fgn/scene.hpp"
#include "fgn/trajectory.hpp"
#include "fgn/training.hpp"

namespace fgn::cli {
namespace {

struct RolloutOptions {
  std::string run, reference, scene, out = "eval", label;
  bool quiet = false;
};

struct Stats {
  double sum = 0, max = 0;
  std::size_t n = 0;
  void add(double v) {
    sum += v;
    max = std::max(max, v);
    ++n;
  }
  double mean() const { return n ? sum / static_cast<double>(n) : 0.0; }
};

int run_rollout(const RolloutOptions& o) {
  const Scene scene = load_scene(o.scene);
  const TrajectoryReader run(o.run), ref(o.reference);
  FGN_EXPECTS(run.num_frames() > 0 && ref.num_frames() > 0, o.run, " or ", o.reference, " holds no frames");
  const HostParticles boundary = ref.boundary();
  const bool moving = has_moving_boundaries(scene);
  const BoundaryBodies bodies = moving ? build_boundary_bodies(scene) : BoundaryBodies{};
  FGN_EXPECTS(!moving || bodies.position.size() == boundary.size(), o.reference, " has ", boundary.size(),
              " boundary particles, the scene ", o.scene, " builds ", bodies.position.size());
  // η* = n0 from the ground truth's first frame (the scene's initial state).
  const TrajectoryFrame first = ref.read_frame(0);
  const HostParticles init = with_fluid(boundary, Span<const Vec3>(first.position.data(), first.size()),
                                        Span<const Vec3>(first.velocity.data(), first.size()));
  const LatticeConstants lattice = initial_lattice_constants(init, scene.physics.l0, scene.solver.mps.re_number_density,
                                                             scene.solver.mps.re_laplacian);
  // Frames are matched by simulated time (runs at different dt compare at equal times).
  std::filesystem::create_directories(o.out);
  const std::string label = o.label.empty() ? run.metadata().solver : o.label;
  const std::string csv_path = o.out + "/rollout_metrics.csv";
  const OutputFile csv = open_output(csv_path, "the rollout metrics");
  std::fprintf(csv.get(), "time_s,run_step,reference_step,chamfer_m,density_deviation_run,density_deviation_reference,"
                    "interior_density_deviation_run,interior_density_deviation_reference,divergence_run,"
                    "divergence_reference,fluid_run,fluid_reference\n");
  std::vector<double> t, cd, ddr, ddg, dvr, dvg;
  Stats s_cd, s_ddr, s_ddg, s_dvr, s_dvg, s_idr, s_idg;
  std::size_t j = 0;
  Progress progress("frame", static_cast<std::int64_t>(run.num_frames()), o.quiet);
  for (std::size_t k = 0; k < run.num_frames(); ++k) {
    const TrajectoryFrameInfo ri = run.frame_info(k);
    const double tol = 0.25 * std::min(run.metadata().dt, ref.metadata().dt);
    while (j + 1 < ref.num_frames() && ref.frame_info(j).time < ri.time - tol) ++j;
    if (std::abs(ref.frame_info(j).time - ri.time) > tol) continue;
    const TrajectoryFrame fr = run.read_frame(k), fg = ref.read_frame(j);
    const double c = chamfer_distance(Span<const Vec3>(fr.position.data(), fr.size()),
                                      Span<const Vec3>(fg.position.data(), fg.size()));
    // A moving boundary where the scene's motion has it at the frame's time, at its velocity.
    HostParticles moved_r, moved_g;
    if (moving) {
      moved_r = boundary_at_time(scene, bodies, fr.time);
      moved_g = boundary_at_time(scene, bodies, fg.time);
    }
    const HostParticles& br = moving ? moved_r : boundary;
    const HostParticles& bg = moving ? moved_g : boundary;
    const FieldMetrics mr = field_metrics(scene, lattice, br, Span<const Vec3>(fr.position.data(), fr.size()),
                                          Span<const Vec3>(fr.velocity.data(), fr.size()));
    const FieldMetrics mg = field_metrics(scene, lattice, bg, Span<const Vec3>(fg.position.data(), fg.size()),
                                          Span<const Vec3>(fg.velocity.data(), fg.size()));
    std::fprintf(csv.get(), "%.6f,%lld,%lld,%.6e,%.6e,%.6e,%.6e,%.6e,%.6e,%.6e,%zu,%zu\n", ri.time,
                 static_cast<long long>(ri.step), static_cast<long long>(ref.frame_info(j).step), c,
                 mr.density_deviation_mean, mg.density_deviation_mean, mr.interior_density_deviation_mean,
                 mg.interior_density_deviation_mean, mr.divergence_mean, mg.divergence_mean, mr.fluid, mg.fluid);
    t.push_back(ri.time);
    cd.push_back(1e3 * c);
    ddr.push_back(mr.density_deviation_mean);
    ddg.push_back(mg.density_deviation_mean);
    dvr.push_back(mr.divergence_mean);
    dvg.push_back(mg.divergence_mean);
    if (ri.step > 0) {  // the initial frame is the same state for both
      s_cd.add(c);
      s_ddr.add(mr.density_deviation_mean);
      s_ddg.add(mg.density_deviation_mean);
      s_idr.add(mr.interior_density_deviation_mean);
      s_idg.add(mg.interior_density_deviation_mean);
      s_dvr.add(mr.divergence_mean);
      s_dvg.add(mg.divergence_mean);
    }
    progress.update(static_cast<std::int64_t>(k + 1), "");
  }
  progress.finish();
  FGN_EXPECTS(!t.empty(), o.run, " and ", o.reference, " share no frame times");

  // Summary (Markdown), as the paper's Table 1.
  const std::string md_path = o.out + "/rollout_summary.md";
  const OutputFile md = open_output(md_path, "the rollout summary");
  auto line = [&](const char* fmt, auto... args) {
    std::fprintf(md.get(), fmt, args...);
    std::printf(fmt, args...);
  };
  line("%s", "");
  line("%s vs %s (%s), %zu frames up to t = %.3f s\n\n", o.run.c_str(), o.reference.c_str(), scene.name.c_str(),
       t.size(), t.back());
  line("| metric | %s mean | %s max | ground truth mean | ground truth max |\n|---|---|---|---|---|\n", label.c_str(),
       label.c_str());
  line("| density deviation | %.4f | %.4f | %.4f | %.4f |\n", s_ddr.mean(), s_ddr.max, s_ddg.mean(), s_ddg.max);
  line("| density deviation (interior) | %.4f | %.4f | %.4f | %.4f |\n", s_idr.mean(), s_idr.max, s_idg.mean(),
       s_idg.max);
  line("| velocity divergence (1/s) | %.4f | %.4f | %.4f | %.4f |\n", s_dvr.mean(), s_dvr.max, s_dvg.mean(), s_dvg.max);
  line("| Chamfer distance to ground truth (mm) | %.2f | %.2f | | |\n", 1e3 * s_cd.mean(), 1e3 * s_cd.max);

  // Plots (paper Fig. 3).
  Plot pd("Density deviation: " + scene.name);
  pd.set_x_label("t [s]").set_y_label("mean |eta - eta*| / eta*");
  pd.add_line(label, t, ddr);
  pd.add_line("MPS ground truth", t, ddg);
  pd.save(o.out + "/density_deviation.png");
  Plot pv("Velocity divergence: " + scene.name);
  pv.set_x_label("t [s]").set_y_label("mean |div u| [1/s]");
  pv.add_line(label, t, dvr);
  pv.add_line("MPS ground truth", t, dvg);
  pv.save(o.out + "/divergence.png");
  Plot pc("Chamfer distance to the ground truth: " + scene.name);
  pc.set_x_label("t [s]").set_y_label("Chamfer distance [mm]");
  pc.add_line(label, t, cd);
  pc.save(o.out + "/chamfer.png");
  if (!o.quiet) std::fprintf(stderr, "wrote %s, %s and plots in %s\n", csv_path.c_str(), md_path.c_str(), o.out.c_str());
  return 0;
}

struct NetsOptions {
  std::string model, net = "all", backend = "auto", out;
  std::vector<std::string> data;
  double first = 0.0, last = 1.0;
  std::size_t frames_per_scene = 0;
};

int run_nets(const NetsOptions& o) {
  const Backend backend = resolve_backend(o.backend);
  FGN_EXPECTS(o.first >= 0 && o.first < o.last && o.last <= 1, "--first/--last must satisfy 0 <= first < last <= 1");
  const nn::FgnModel model = nn::load_model(o.model);
  const TrainingData data = load_training_data(o.data);
  Context ctx(backend);
  const std::vector<nn::NetRole> roles = nn::parse_net_roles(o.net);
  OutputFile csv;
  if (!o.out.empty()) {
    csv = open_output(o.out, "the per-frame errors");
    std::fprintf(csv.get(), "net,scene,frame,rows,loss,nmae,relative_l1,rmse,tolerance,label_tolerance\n");
  }
  std::printf("| net | frames | loss (standardised) | normalised MAE (eq. 31), mean ± sd (median) | relative L1 (pooled) | RMSE | "
              "relative tolerance (eq. 32), mean ± sd (median) | MPS label's tolerance |\n|---|---|---|---|---|---|---|---|\n");
  for (nn::NetRole role : roles) {
    FGN_EXPECTS(model.has(role), o.model, " holds no ", nn::to_string(role), " network");
    const auto errs = evaluate_network(ctx, data, model.net(role), model.l0, o.first, o.last, o.frames_per_scene);
    auto mean_sd = [&](auto get) {
      double s = 0, q = 0;
      for (const auto& e : errs) {
        s += get(e);
        q += get(e) * get(e);
      }
      const double n = static_cast<double>(std::max<std::size_t>(1, errs.size()));
      const double m = s / n;
      return std::pair<double, double>{m, std::sqrt(std::max(0.0, q / n - m * m))};
    };
    // The median beside the mean: a frame near rest has little |label| to divide by, and a few such
    // frames can carry the mean of the normalised figures.
    auto median = [&](auto get) {
      std::vector<double> v;
      for (const auto& e : errs) v.push_back(get(e));
      if (v.empty()) return 0.0;
      std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2), v.end());
      const double hi = v[v.size() / 2];
      if (v.size() % 2 == 1) return hi;
      return 0.5 * (hi + *std::max_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2)));
    };
    const auto loss = mean_sd([](const NetFrameError& e) { return e.loss; });
    const auto nmae = mean_sd([](const NetFrameError& e) { return e.nmae; });
    const double nmae_median = median([](const NetFrameError& e) { return e.nmae; });
    // Relative L1 pooled over the frames (frames at rest have almost no label to divide by).
    double err_sum = 0, label_sum = 0;
    for (const auto& e : errs) {
      err_sum += e.abs_error_sum;
      label_sum += e.abs_label_sum;
    }
    const double l1 = label_sum > 0 ? err_sum / label_sum : 0.0;
    const auto rmse = mean_sd([](const NetFrameError& e) { return e.rmse; });
    const auto tol = mean_sd([](const NetFrameError& e) { return e.tolerance; });
    const auto ltol = mean_sd([](const NetFrameError& e) { return e.label_tolerance; });
    const bool prs = role == nn::NetRole::pressure;
    char tol_s[64] = "", ltol_s[64] = "";
    if (prs) {
      std::snprintf(tol_s, sizeof tol_s, "%.2f%% ± %.2f%% (median %.2f%%)", 100 * tol.first, 100 * tol.second,
                    100 * median([](const NetFrameError& e) { return e.tolerance; }));
      std::snprintf(ltol_s, sizeof ltol_s, "%.2f%%", 100 * ltol.first);
    }
    std::printf("| %s | %zu | %.4g | %.2f%% ± %.2f%% (median %.2f%%) | %.2f%% | %.4g | %s | %s |\n", nn::to_string(role),
                errs.size(), loss.first, 100 * nmae.first, 100 * nmae.second, 100 * nmae_median, 100 * l1, rmse.first,
                tol_s, ltol_s);
    std::fflush(stdout);
    if (csv)
      for (const auto& e : errs)
        std::fprintf(csv.get(), "%s,%zu,%zu,%zu,%.6e,%.6e,%.6e,%.6e,%.6e,%.6e\n", nn::to_string(role), e.scene, e.frame,
                     e.rows, e.loss, e.nmae, e.relative_l1, e.rmse, e.tolerance, e.label_tolerance);
  }
  return 0;
}

struct StepsOptions {
  std::string model, backend = "auto";
  std::vector<std::string> data;
  std::size_t frames_per_scene = 20;
};

// Table 4: from the MPS state of frame f, one and two FGN steps against frames f+1 and f+2 (which
// must be the next steps), particles matched by id; squared errors in units of l0².
int run_steps(const StepsOptions& o) {
  const Backend backend = resolve_backend(o.backend);
  const nn::FgnModel model = nn::load_model(o.model);
  Context ctx(backend);
  double sum1 = 0, sum2 = 0;
  std::size_t n1 = 0, n2 = 0, starts = 0;
  for (const std::string& path : o.data) {
    const DatasetReader r(path);
    for (std::size_t k = 0; k < r.num_scenes(); ++k) {
      const DatasetSceneInfo& info = r.scene(k);
      const std::size_t frames = r.num_frames(k);
      if (frames < 3) continue;
      const Scene scene = scene_of(info);
      const HostParticles& boundary = r.boundary(k);
      const std::size_t every = std::max<std::size_t>(1, (frames - 2) / std::max<std::size_t>(1, o.frames_per_scene));
      for (std::size_t f = 0; f + 2 < frames; f += every) {
        const LabelFrame a = r.read_frame(k, f), b = r.read_frame(k, f + 1), c = r.read_frame(k, f + 2);
        FGN_EXPECTS(b.step == a.step + 1 && c.step == a.step + 2, path, ": scene '", info.name,
                    "' is not recorded every step (record it with fgn generate --every 1)");
        const HostParticles state = with_fluid(boundary, Span<const Vec3>(a.x.data(), a.fluid()),
                                               Span<const Vec3>(a.v.data(), a.fluid()));
        // Particle ids of the solver are its initial indices: map them back to the frame's ids.
        std::vector<std::uint32_t> frame_id(state.size(), 0);
        for (std::size_t i = 0; i < a.fluid(); ++i) frame_id[boundary.size() + i] = a.id[i];
        FgnSolver solver(ctx, scene, state, model, o.model, &info.lattice);
        for (int s = 1; s <= 2; ++s) {
          solver.step();
          const LabelFrame& truth = s == 1 ? b : c;
          std::unordered_map<std::uint32_t, Vec3> at;
          for (std::size_t i = 0; i < truth.fluid(); ++i) at.emplace(truth.id[i], truth.x[i]);
          const ParticleSet& ps = solver.particles();
          const auto x = ps.position.to_host();
          const auto id = ps.id.to_host();
          const double l0 = info.physics.l0;
          for (std::size_t i = ps.fluid_begin(); i < ps.size(); ++i) {
            const auto it = at.find(frame_id.at(id[i]));
            if (it == at.end()) continue;
            const double e2 = static_cast<double>(norm2(x[i] - it->second)) / (l0 * l0);
            (s == 1 ? sum1 : sum2) += e2;
            ++(s == 1 ? n1 : n2);
          }
        }
        ++starts;
      }
    }
  }
  FGN_EXPECTS(starts > 0, "no scene of the data has three consecutive frames");
  std::printf("| start states | one-step position MSE (l0²) | two-step position MSE (l0²) |\n|---|---|---|\n");
  std::printf("| %zu | %.4e | %.4e |\n", starts, sum1 / static_cast<double>(std::max<std::size_t>(1, n1)),
              sum2 / static_cast<double>(std::max<std::size_t>(1, n2)));
  return 0;
}

}  // namespace

void add_eval_command(CLI::App& app) {
  auto* cmd = app.add_subcommand("eval", "Metrics of rollouts and networks (DESIGN.md §6)");
  cmd->require_subcommand(1);

  auto r = std::make_shared<RolloutOptions>();
  auto* roll = cmd->add_subcommand("rollout", "Density deviation, divergence and Chamfer distance against the MPS ground truth");
  roll->add_option("run", r->run, "Trajectory to score (fgn simulate)")->required()->check(CLI::ExistingFile);
  roll->add_option("--reference", r->reference, "Ground-truth trajectory of the same scene")->required()->check(CLI::ExistingFile);
  roll->add_option("--scene", r->scene, "The scene file both were run from")->required()->check(CLI::ExistingFile);
  roll->add_option("--out", r->out, "Folder for the CSV, the summary and the plots")->capture_default_str();
  roll->add_option("--label", r->label, "Name of the run in tables and plots (default: its solver)");
  roll->add_flag("-q,--quiet", r->quiet, "No progress output");
  roll->callback([r] {
    const int rc = run_rollout(*r);
    if (rc != 0) throw CLI::RuntimeError(rc);
  });

  auto n = std::make_shared<NetsOptions>();
  auto* nets = cmd->add_subcommand("nets", "Each network's errors on dataset frames (paper Table 2)");
  nets->add_option("--model", n->model, "Model file")->required()->check(CLI::ExistingFile);
  nets->add_option("--data", n->data, "Dataset files (fgn generate)")->required()->check(CLI::ExistingFile);
  nets->add_option("--net", n->net, "advection, collision, pressure or all")
      ->check(CLI::IsMember({"advection", "collision", "pressure", "all"}))
      ->capture_default_str();
  nets->add_option("--first", n->first, "First fraction of every scene's frames used")->capture_default_str();
  nets->add_option("--last", n->last, "End fraction of every scene's frames used")->capture_default_str();
  nets->add_option("--frames-per-scene", n->frames_per_scene, "At most this many frames per scene, evenly spaced (0: all)")
      ->capture_default_str();
  nets->add_option("--backend", n->backend, "auto, cpu or cuda")->check(CLI::IsMember({"auto", "cpu", "cuda"}))->capture_default_str();
  nets->add_option("--csv", n->out, "Per-frame errors (CSV)");
  nets->callback([n] {
    const int rc = run_nets(*n);
    if (rc != 0) throw CLI::RuntimeError(rc);
  });

  auto st = std::make_shared<StepsOptions>();
  auto* steps = cmd->add_subcommand("steps", "One- and two-step position error from ground-truth states (paper Table 4)");
  steps->add_option("--model", st->model, "Model file")->required()->check(CLI::ExistingFile);
  steps->add_option("--data", st->data, "Dataset files recorded every step (fgn generate --every 1)")
      ->required()
      ->check(CLI::ExistingFile);
  steps->add_option("--frames-per-scene", st->frames_per_scene, "Start states per scene, evenly spaced")
      ->capture_default_str();
  steps->add_option("--backend", st->backend, "auto, cpu or cuda")->check(CLI::IsMember({"auto", "cpu", "cuda"}))->capture_default_str();
  steps->callback([st] {
    const int rc = run_steps(*st);
    if (rc != 0) throw CLI::RuntimeError(rc);
  });
}

}  // namespace fgn::cli
