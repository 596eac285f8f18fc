// Training datasets: labels recorded from MPS steps round-trip through the file, the derived
// intermediate states equal the solver's, and bad files are refused with clear errors.
#include <gtest/gtest.h>

#include <cstdio>
#include <fstream>
#include <string>

#include "fgn/dataset.hpp"
#include "fgn/label_recorder.hpp"
#include "fgn/mps.hpp"
#include "test_util.hpp"

namespace fgn {
namespace {

std::string temp_path(const std::string& name) { return std::string(FGN_BINARY_DIR) + "/" + name; }

const char* small_dam = R"({
  "container": {"min": [0.025, 0.025, 0.025], "max": [0.625, 0.225, 0.525]},
  "fluid": [{"shape": "box", "min": [0.025, 0.025, 0.025], "max": [0.225, 0.225, 0.325]}]
})";

// Records labels and, independently, the solver's x* (observed in on_collision).
struct CheckingRecorder : LabelRecorder {
  std::vector<std::vector<Vec3>> x_star;
  using LabelRecorder::LabelRecorder;
  void on_collision(std::int64_t step, const ParticleSet& s, Span<const Vec3> dv) override {
    LabelRecorder::on_collision(step, s, dv);
    const auto x = s.position.to_host();
    x_star.emplace_back(x.begin() + static_cast<std::ptrdiff_t>(s.fluid_begin()), x.end());
  }
};

TEST(Dataset, LabelsRoundTripAndDeriveTheIntermediateStates) {
  const Scene scene = parse_scene(small_dam, "small dam");
  const HostParticles initial = build_particles(scene);
  Context ctx(Backend::cpu);
  MpsSolver solver(ctx, scene, initial);
  const std::string path = temp_path("dataset_roundtrip.h5");
  std::remove(path.c_str());
  std::vector<LabelFrame> written;
  {
    DatasetWriter writer(path, true);
    DatasetSceneInfo info;
    info.name = "small";
    info.split = "train";
    info.physics = scene.physics;
    info.mps = scene.solver.mps;
    info.lattice = solver.lattice();
    writer.begin_scene(info, initial);
    CheckingRecorder rec(scene.solver.mps.surface_beta, solver.lattice().n0, 1, [&](const LabelFrame& f) {
      writer.write_frame(f);
      written.push_back(f);
    });
    solver.set_observer(&rec);
    for (int i = 0; i < 12; ++i) solver.step();
    writer.end_scene();
    writer.close();
    ASSERT_EQ(written.size(), 12u);
    // x* derived from the stored state equals what the solver had (same float operations).
    const IntermediateStates s = intermediate_states(written[7], scene.physics.dt);
    ASSERT_EQ(s.x_star.size(), rec.x_star[7].size());
    for (std::size_t i = 0; i < s.x_star.size(); ++i) ASSERT_EQ(s.x_star[i], rec.x_star[7][i]) << i;
  }
  DatasetReader reader(path);
  ASSERT_EQ(reader.num_scenes(), 1u);
  EXPECT_EQ(reader.scene(0).name, "small");
  EXPECT_NEAR(reader.scene(0).lattice.n0, solver.lattice().n0, 1e-9);
  EXPECT_EQ(reader.boundary(0).size(), initial.counts().boundary());
  ASSERT_EQ(reader.num_frames(0), 12u);
  for (std::size_t k = 0; k < 12; ++k) {
    const LabelFrame f = reader.read_frame(0, k);
    EXPECT_EQ(f.step, written[k].step);
    EXPECT_EQ(f.id, written[k].id);
    EXPECT_EQ(f.x, written[k].x);
    EXPECT_EQ(f.a_adv, written[k].a_adv);
    EXPECT_EQ(f.dv, written[k].dv);
    EXPECT_EQ(f.p, written[k].p);
    EXPECT_EQ(f.wall_index, written[k].wall_index);
    EXPECT_EQ(f.wall_p, written[k].wall_p);
  }
  // Labels are physical: gravity dominates a_adv; the pressure (the solution before the clamp at 0)
  // is mostly positive, hydrostatic in size.
  const LabelFrame f = reader.read_frame(0, 11);
  double pmax = 0;
  std::size_t negative = 0;
  for (std::size_t i = 0; i < f.fluid(); ++i) {
    EXPECT_NEAR(f.a_adv[i].z, -9.8065f, 1e-3f);
    negative += f.p[i] < 0.f;
    pmax = std::max(pmax, static_cast<double>(f.p[i]));
  }
  EXPECT_GT(pmax, 100.0);
  EXPECT_LT(negative, f.fluid() / 4);
  EXPECT_THROW(reader.read_frame(0, 12), Error);
  EXPECT_THROW(reader.scene(1), Error);
}

TEST(Dataset, BadFilesAreRefused) {
  EXPECT_THROW(DatasetReader(temp_path("no_such_dataset.h5")), Error);
  const std::string garbage = temp_path("garbage_dataset.h5");
  {
    std::ofstream out(garbage, std::ios::binary);
    out << "this is not an HDF5 file at all";
  }
  EXPECT_THROW(DatasetReader{garbage}, Error);
  // A trajectory-like file with another format name.
  const std::string other = temp_path("other_format.h5");
  std::remove(other.c_str());
  {
    DatasetWriter w(other, true);
    w.close();
  }
  // Truncating a valid dataset file makes it unreadable, with an error (not a crash).
  std::ifstream in(other, std::ios::binary);
  std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  in.close();
  {
    std::ofstream cut(other, std::ios::binary | std::ios::trunc);
    cut.write(bytes.data(), static_cast<std::streamsize>(bytes.size() / 2));
  }
  EXPECT_THROW(DatasetReader{other}, Error);
}

}  // namespace
}  // namespace fgn
