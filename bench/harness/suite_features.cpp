// Suite "features": what each optional stage of the step costs. The step pipeline is composed from
// the scene (no obstacle, emitter, sink or moving boundary: that stage does not exist; a static
// boundary is binned once), so the same dam collapse is timed plain and with one feature added at a
// time: a static obstacle out of the flow's way, an emitter and a sink, and a container that moves
// (a slow oscillation of half a spacing, so the flow stays that of the plain scene).
#include <cstdio>

#include "fgn/build_info.hpp"
#include "fgn/fgn_solver.hpp"
#include "fgn/mps.hpp"
#include "harness/harness.hpp"

namespace fgn::bench {
namespace {

struct Feature {
  std::string label;
  Scene scene;
};

std::vector<Feature> feature_scenes(const Scene& base) {
  const float l0 = base.physics.l0;
  const Aabb in = base.container.interior;
  std::vector<Feature> out;
  out.push_back({"plain", base});

  Feature obstacle{"+ static obstacle", base};
  Obstacle box;
  box.box = {{in.max.x - 8 * l0, in.min.y + 2 * l0, in.min.z}, {in.max.x - 2 * l0, in.max.y - 2 * l0, in.min.z + 6 * l0}};
  obstacle.scene.obstacles.push_back(box);
  out.push_back(obstacle);

  Feature inflow{"+ emitter and sink", base};
  Emitter e;
  e.center = {0.5f * (in.min.x + in.max.x), 0.5f * (in.min.y + in.max.y), in.max.z - 2 * l0};
  e.velocity = {0.f, 0.f, -1.f};
  e.radius = 1.5f * l0;
  inflow.scene.emitters.push_back(e);
  Sink sink;
  sink.box = {{in.max.x - 3 * l0, in.min.y, in.min.z}, {in.max.x, in.min.y + 3 * l0, in.min.z + 3 * l0}};
  inflow.scene.sinks.push_back(sink);
  out.push_back(inflow);

  Feature moving{"+ moving container", base};
  moving.scene.container.motion.translation = Motion::Translation::oscillation;
  moving.scene.container.motion.amplitude = {0.5 * l0, 0.0, 0.0};
  moving.scene.container.motion.period = 2.0;
  out.push_back(moving);
  return out;
}

}  // namespace

SuiteResult run_features(const Options& o) {
  const int warmup = o.warmup > 0 ? o.warmup : (o.quick ? 2 : 10);
  const int steps = o.steps > 0 ? o.steps : (o.quick ? 5 : 100);
  const int stage_steps = o.quick ? 3 : std::max(10, steps / 2);
  const Scene base = o.quick ? dam_collapse_scene(500, 0) : load_scene(std::string(source_dir()) + "/scenes/dam_collapse_30k.json");
  std::string model_desc;
  const nn::FgnModel model = benchmark_model(o, base.physics.l0, base.physics.dt, &model_desc);
  Context ctx(o.backend);

  struct Row {
    std::string label;
    std::size_t boundary = 0, fluid = 0;
    StepTiming mps, fgn;
  };
  std::vector<Row> rows;
  for (const Feature& f : feature_scenes(base)) {
    if (o.verbose) std::fprintf(stderr, "fgn bench features: %s\n", f.label.c_str());
    const HostParticles initial = build_particles(f.scene);
    Row row{f.label, initial.counts().boundary(), initial.counts().fluid, {}, {}};
    {
      MpsSolver solver(ctx, f.scene, initial);
      row.mps = time_solver(ctx, solver, warmup, steps, stage_steps);
    }
    {
      FgnSolver solver(ctx, f.scene, initial, model, model_desc);
      solver.set_fused_inference(ctx.is_cuda());
      row.fgn = time_solver(ctx, solver, warmup, steps, stage_steps);
    }
    rows.push_back(std::move(row));
  }

  SuiteResult r;
  r.name = "features";
  Table t;
  t.title = "Cost of each optional stage, " + base.name + " (" + fmt_count(rows.front().fluid) + " fluid)";
  t.header = {"scene", "boundary particles", "MPS ms/step", "vs plain", "MPS bookkeeping ms", "FGN ms/step", "vs plain",
              "FGN bookkeeping ms"};
  const double mps0 = rows.front().mps.median_ms, fgn0 = rows.front().fgn.median_ms;
  const auto pct = [](double v, double ref) { return (v >= ref ? "+" : "") + fmt(100.0 * (v - ref) / ref, 2) + " %"; };
  for (const Row& row : rows)
    t.rows.push_back({row.label, fmt_count(row.boundary), fmt(row.mps.median_ms), pct(row.mps.median_ms, mps0),
                      fmt(row.mps.stage_ms.at(mps_bookkeeping)), fmt(row.fgn.median_ms), pct(row.fgn.median_ms, fgn0),
                      fmt(row.fgn.stage_ms.at(fgn_bookkeeping))});
  t.notes = std::to_string(warmup) + " warm-up and " + std::to_string(steps) +
            " timed steps per row, one process. The bookkeeping stage holds removal, reordering, inflow, the "
            "health check and the moving boundary's placement and binning. The obstacle is a box at the far end "
            "of the tank, the emitter a disc of 9 particles per layer above the tank's middle (1 m/s down), the "
            "sink a box in the far corner, the container oscillates by 0.5 l0 over 2 s. FGN model: " +
            model_desc + (ctx.is_cuda() ? ", fused inference." : ".");
  r.tables.push_back(t);
  r.data["scene"] = base.name;
  r.data["model"] = model_desc;
  r.data["rows"] = nlohmann::json::array();
  for (const Row& row : rows)
    r.data["rows"].push_back({{"scene", row.label}, {"boundary", row.boundary}, {"fluid", row.fluid},
                              {"mps", row.mps.json()}, {"fgn", row.fgn.json()}});
  return r;
}

}  // namespace fgn::bench
