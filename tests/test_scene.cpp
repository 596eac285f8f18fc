// Scenes: every shipped scene file builds with the counts its geometry gives by hand (and the
// reference's counts where the construction is the same), every kind of mistake in a scene file is
// an fgn::Error naming the key path, layering and ordering rules on small hand-counted shapes, the
// deterministic random velocities, the .npz reader (reference files, deflate, corrupt archives) and
// the MPS constants of the initial lattice.
#include <gtest/gtest.h>
#include <zlib.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "fgn/context.hpp"
#include "fgn/error.hpp"
#include "fgn/mps_constants.hpp"
#include "fgn/neighbor_search.hpp"
#include "fgn/scene.hpp"
#include "test_util.hpp"

namespace fgn {
namespace {

namespace fs = std::filesystem;

// --- helpers ----------------------------------------------------------------------------------------

struct Counts {
  std::size_t fluid = 0, wall = 0, dummy = 0;
};
Counts operator+(Counts a, Counts b) { return {a.fluid + b.fluid, a.wall + b.wall, a.dummy + b.dummy}; }

// Hand count of an open-top tank with 2 wall + 2 dummy layers around an interior of nx × ny × nz
// lattice points: the floor has 2 full wall planes of (nx+4)(ny+4) and 2 full dummy planes of
// (nx+8)(ny+8); every wall ring level (nz of them) holds (nx+4)(ny+4) − nx·ny, every dummy ring level
// (nz + 2: the interior levels and the two wall floor planes) (nx+8)(ny+8) − (nx+4)(ny+4).
Counts open_tank(std::size_t nx, std::size_t ny, std::size_t nz) {
  const std::size_t w = (nx + 4) * (ny + 4), d = (nx + 8) * (ny + 8);
  return {0, 2 * w + nz * (w - nx * ny), 2 * d + (nz + 2) * (d - w)};
}

// Hand count of a radius-0.30 m cylinder at l0 = 0.05 m over `levels` lattice levels: rings at
// r = 0.275, 0.225, 0.175, 0.125, 0.075, 0.025 m with round(2π r / l0) = 35, 28, 22, 16, 9, 3 points
// (113 per level; the innermost ring at exactly ½ l0 leaves no gap for a centre point). Radial layers
// 1..6 → rings 0, 1 wall, 2, 3 dummy, 4, 5 hollow, except near the caps, where the layer is the depth
// below the top (above the bottom): the two end levels on each side are all wall (113), the next
// two have 63 wall and 50 dummy, the others 63 wall and 38 dummy.
Counts cylinder_r030(std::size_t levels) {
  return {0, 4 * 113 + 4 * 63 + (levels - 8) * 63, 4 * 50 + (levels - 8) * 38};
}

Counts fluid(std::size_t n) { return {n, 0, 0}; }
Counts solid_wall(std::size_t n) { return {0, n, 0}; }

// Expected counts of every shipped scene (relative to scenes/).
const std::map<std::string, Counts>& expected_counts() {
  static const std::map<std::string, Counts> table = [] {
    std::map<std::string, Counts> t;
    t["dam_collapse_4k.json"] = fluid(4000) + open_tank(40, 20, 42);
    t["dam_collapse_30k.json"] = fluid(30000) + open_tank(80, 40, 40);
    t["dam_collapse_200k.json"] = fluid(200000) + open_tank(160, 80, 67);
    t["dam_collapse_1m.json"] = fluid(1000000) + open_tank(256, 125, 134);
    // The ledge: a 30 × 25 × 20 box with 2 + 2 layers: 15000 − 26·21·16 wall, 26·21·16 − 22·17·12 dummy.
    t["water_fall_25k.json"] = fluid(25000) + open_tank(70, 25, 70) + Counts{0, 15000 - 8736, 8736 - 4488};
    t["hydrostatic_tank.json"] = fluid(2000) + open_tank(20, 10, 20);
    // Moving containers: built where they start.
    t["moving_container.json"] = fluid(3200) + open_tank(20, 20, 20);
    t["sloshing_tank.json"] = fluid(960) + open_tank(20, 6, 16);
    // Mesh scenes: the tank by hand; the bunny's own points and the bunny-shaped fluid as the mesh gives
    // them (tests/test_mesh.cpp checks the mesh queries against brute force and fluid against volume).
    t["bunny_obstacle.json"] = fluid(4800) + open_tank(40, 30, 50) + Counts{0, 828, 248};
    t["viscous_bunnies.json"] = fluid(3289) + open_tank(60, 30, 50);
    t["terrain_reservoir.json"] = open_tank(40, 40, 40) + Counts{0, 7274, 2564};
    // A radius-0.15 m cylinder over 20 levels: rings of 16, 9, 3 points (radial layers 1, 2 wall, 3
    // dummy), the two end levels on each side all wall: 4·28 + 16·25 wall, 16·3 dummy. The channel's
    // block of 59 × 20 × 10 less the 26 points per level the cylinder cuts out.
    t["flow_around_cylinder.json"] = fluid(11800 - 260) + open_tank(60, 20, 20) + Counts{0, 4 * 28 + 16 * 25, 16 * 3};
    // The reference files as shipped (reference §8).
    t["reference_dam_col_4k.json"] = {4000, 12740, 15796};
    t["reference_water_box.json"] = {9000, 23560, 28296};
    t["validation/dam_break_2d.json"] = fluid(25 * 4 * 50) + open_tank(125, 4, 100);
    t["validation/dam_break_2d_coarse.json"] = fluid(10 * 4 * 20) + open_tank(50, 4, 25);
    // The resolution study at a = 0.25 m (validation/README.md): l0 = a/N for N = 10, 15, 20, 30, 35,
    // 40, 50, 100: N × 4 × 2N fluid in a tank of 5N × 4 × 4N.
    for (const auto& [file, n] : std::vector<std::pair<const char*, std::size_t>>{
             {"025", 10}, {"0167", 15}, {"0125", 20}, {"0083", 30}, {"0071", 35}, {"00625", 40}, {"005", 50},
             {"0025", 100}})
      t[detail::concat("validation/dam_break_2d_l0_", file, ".json")] = fluid(n * 4 * 2 * n) + open_tank(5 * n, 4, 4 * n);
    // The slab study at l0 = a/25: the slab 8, 16 and 32 particles thick instead of 4.
    for (std::size_t n : {8, 16, 32})
      t[detail::concat("validation/dam_break_2d_slab", n, ".json")] = fluid(25 * n * 50) + open_tank(125, n, 100);
    // The PPE source study at l0 = a/25: dam_break_2d.json with another density weight γ.
    for (const char* gamma : {"0.01", "0.05", "0.5", "1"})
      t[detail::concat("validation/dam_break_2d_gamma", gamma, ".json")] = fluid(25 * 4 * 50) + open_tank(125, 4, 100);

    // Training and test scenes (reference §8): 3 × 2 m tanks are 60 × 40 cells, 2 × 2 m tanks 40 × 40,
    // walls to z = 2.05 m (41 levels). The tank counts equal the reference's (22688 wall / 25792 dummy
    // and 17648 / 20432), as do the solid wall boxes (2500, 3146); cylinders are this project's rings.
    const Counts t32 = open_tank(60, 40, 41), t22 = open_tank(40, 40, 41);
    EXPECT_EQ(t32.wall, 22688u);
    EXPECT_EQ(t32.dummy, 25792u);
    EXPECT_EQ(t22.wall, 17648u);
    EXPECT_EQ(t22.dummy, 20432u);
    const Counts cyl25 = cylinder_r030(25), cyl26 = cylinder_r030(26);
    const std::map<int, Counts> training = {
        {0, fluid(11990) + t32},         {1, fluid(6600) + t32 + cyl25},  {2, fluid(6400) + t32 + cyl25},
        {3, fluid(4600) + t32 + cyl25},  {4, fluid(2600) + t22},          {5, fluid(5440) + t22},
        {6, fluid(5700) + t22},          {7, fluid(4800) + t32 + cyl25},  {8, fluid(6400) + t32 + solid_wall(2500)},
        {9, fluid(4600) + t32 + cyl25},  {10, fluid(6800) + t32 + cyl25}, {11, fluid(7400) + t32 + cyl25},
        {12, fluid(7600) + t22},
        // The reference's sphere has 5017 particles; no lattice-centred sphere holds exactly that many,
        // the shipped r = 0.532 m gives the nearest count (lattice points with i² + j² + k² ≤ 113).
        {13, fluid(5041) + t22},
        {14, fluid(5120) + t22},         {15, fluid(6000) + t32 + solid_wall(2500)},
        {16, fluid(4000) + t32 + solid_wall(2500)},
        {17, fluid(5800) + t32 + cyl25}, {18, fluid(4400) + t32 + cyl25}, {19, fluid(8000) + t32 + cyl25}};
    for (const auto& [i, c] : training) t[detail::concat("training/case", i < 10 ? "0" : "", i, ".json")] = c;
    t["test/case0.json"] = fluid(4800) + t32 + cyl26;
    t["test/case1.json"] = fluid(9200) + t32;
    t["test/case2.json"] = fluid(6600) + t32 + solid_wall(3146);
    t["test/case3.json"] = fluid(5200) + t32 + cyl26;
    t["test/case4.json"] = fluid(5200) + t32 + cyl26;
    return t;
  }();
  return table;
}

std::vector<std::string> shipped_scenes() {
  std::vector<std::string> files;
  const fs::path root = test::source_path("scenes");
  for (const auto& e : fs::recursive_directory_iterator(root))
    if (e.is_regular_file() && e.path().extension() == ".json") files.push_back(e.path().lexically_relative(root).generic_string());
  std::sort(files.begin(), files.end());
  return files;
}

Scene scene_from(const std::string& json) { return parse_scene(json, "t.json"); }
HostParticles build(const std::string& json) { return build_particles(scene_from(json)); }

// Pairs of distinct particles closer than `radius` (each pair counted twice), by the project's search.
std::size_t close_pairs(const HostParticles& p, float radius) {
  if (p.size() == 0) return 0;
  Context ctx(Backend::cpu);
  Vec3 lo, hi;
  p.bounds(lo, hi);
  CellGrid grid(MemorySpace::host, make_grid(lo, hi, radius, 4 * p.size() + 1024));
  grid.bin_async(ctx, Span<const Vec3>(p.position.data(), p.size()), 0);
  NeighborList list(MemorySpace::host);
  find_neighbors(ctx, {Span<const Vec3>(p.position.data(), p.size()), 0}, radius, {&grid}, list);
  return list.num_entries();
}

// The message of the fgn::Error `f` throws ("" and a test failure when it throws nothing).
template <class F>
std::string error_of(F&& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  ADD_FAILURE() << "no fgn::Error thrown";
  return "";
}

fs::path temp_dir() {
  const fs::path d = fs::temp_directory_path() / detail::concat("fgn_test_scene_", ::testing::UnitTest::GetInstance()->random_seed(), "_",
                                                                  std::random_device{}());
  fs::create_directories(d);
  return d;
}

// --- shipped scene files ----------------------------------------------------------------------------

TEST(SceneFiles, EveryShippedSceneHasExpectedCounts) {
  // A new scene file needs an entry in the table above (and so a hand count).
  std::vector<std::string> listed;
  for (const auto& [file, c] : expected_counts()) listed.push_back(file);
  EXPECT_EQ(shipped_scenes(), listed);
}

class SceneFilesBuild : public ::testing::TestWithParam<std::string> {};

TEST_P(SceneFilesBuild, BuildsWithExpectedCountsOrderAndSpacing) {
  const std::string rel = GetParam();
  const Scene scene = load_scene(test::source_path("scenes/" + rel));
  EXPECT_FALSE(scene.description.empty()) << rel;
  const HostParticles p = build_particles(scene);
  const ParticleCounts c = p.counts();
  const auto it = expected_counts().find(rel);
  ASSERT_NE(it, expected_counts().end()) << rel;
  EXPECT_EQ(c.fluid, it->second.fluid) << rel;
  EXPECT_EQ(c.wall, it->second.wall) << rel;
  EXPECT_EQ(c.dummy, it->second.dummy) << rel;
  EXPECT_TRUE(p.is_sorted_by_kind()) << rel;

  // No two particles closer than ½ l0: the shipped scenes never place a cylinder against another
  // shape (that is the only construction that may; see SceneGeometry.CylinderAgainstContainer).
  EXPECT_EQ(close_pairs(p, 0.5f * scene.physics.l0), 0u) << rel;

  // The domain holds every particle at the start.
  const Aabb d = scene_domain(scene, p);
  for (const Vec3& x : p.position) {
    ASSERT_TRUE(x.x >= d.min.x && x.y >= d.min.y && x.z >= d.min.z && x.x <= d.max.x && x.y <= d.max.y &&
                x.z <= d.max.z)
        << rel << ": (" << x.x << ", " << x.y << ", " << x.z << ") outside the domain";
  }

  // Initial velocities: inside the scene's range; boundary particles at rest.
  const VelocitySpec& v = scene.initial_velocity;
  for (std::size_t i = 0; i < p.size(); ++i) {
    const Vec3 u = p.velocity[i];
    if (p.kind[i] != ParticleKind::fluid || scene.particles_file) {
      ASSERT_TRUE(u == Vec3{}) << rel << ": particle " << i;
    } else if (v.type == VelocitySpec::Type::uniform_random) {
      ASSERT_TRUE(u.x >= v.min.x && (u.x < v.max.x || v.min.x == v.max.x) && u.y == v.min.y && u.z == v.min.z) << rel;
    } else {
      ASSERT_TRUE(u == v.value) << rel;
    }
  }
}

// "training/case00.json" → "training_case00".
std::string test_name_of(const ::testing::TestParamInfo<std::string>& param) {
  std::string name = param.param.substr(0, param.param.size() - 5);
  for (char& ch : name)
    if (!std::isalnum(static_cast<unsigned char>(ch))) ch = '_';
  return name;
}

INSTANTIATE_TEST_SUITE_P(SceneShipped, SceneFilesBuild, ::testing::ValuesIn(shipped_scenes()), test_name_of);

TEST(SceneFiles, TrainingScenesStartWithRandomXVelocity) {
  for (int i = 0; i < 20; ++i) {
    const Scene s = load_scene(test::source_path(detail::concat("scenes/training/case", i < 10 ? "0" : "", i, ".json")));
    EXPECT_EQ(s.initial_velocity.type, VelocitySpec::Type::uniform_random);
    EXPECT_EQ(s.initial_velocity.seed, static_cast<std::uint64_t>(i));
    EXPECT_EQ(s.initial_velocity.max.x, 1.f);
    EXPECT_EQ(s.run.steps, 1000);
  }
  EXPECT_EQ(load_scene(test::source_path("scenes/test/case1.json")).initial_velocity.type,
            VelocitySpec::Type::constant);
}

// --- parsing and errors -------------------------------------------------------------------------------

TEST(SceneParse, ReadsEveryKeyOfTheFormat) {
  const Scene s = scene_from(R"({
    "name": "full", "description": "every key",
    "physics": {"l0": 0.04, "dt": 0.001, "density": 998, "gravity": [0, 0, -9.81], "viscosity": 1e-5},
    "lattice_origin": [0.01, 0, 0],
    "container": {"min": [0.03, 0.02, 0.02], "max": [2.03, 1.02, 2.02], "wall_layers": 3, "dummy_layers": 1, "open_top": false},
    "fluid": [{"shape": "box", "min": [0.03, 0.02, 0.02], "max": [0.51, 0.5, 0.5],
               "velocity": {"type": "constant", "value": [1, 0, 0]}, "cut_obstacles": true},
              {"shape": "sphere", "center": [1.5, 0.5, 1.5], "radius": 0.2}],
    "obstacles": [{"shape": "box", "min": [1, 0.02, 0.02], "max": [1.2, 1.02, 0.5], "wall_layers": 2, "dummy_layers": 0},
                  {"shape": "cylinder", "center": [1.5, 0.5], "radius": 0.2, "z": [0.02, 0.5]},
                  {"shape": "sphere", "center": [0.5, 0.5, 1.5], "radius": 0.2, "wall_layers": 1, "dummy_layers": 3}],
    "initial_velocity": {"type": "uniform_random", "min": [0, -1, 0], "max": [1, 1, 0], "seed": 18446744073709551615},
    "domain": {"min": [-1, -1, -1], "max": [3, 2, 4]},
    "solver": {"type": "fgn", "max_speed": 20,
               "mps": {"re_number_density": 2.2, "re_laplacian": 3.2, "collision_distance": 0.9, "restitution": 0.5,
                       "surface_beta": 0.95, "gamma": 0.1, "cg_tolerance": 1e-6, "cg_relative": false,
                       "cg_max_iterations": 50, "cg_jacobi": false, "cg_warm_start": true},
               "fgn": {"model": "models/fgn.bin"}},
    "run": {"steps": 1e3},
    "output": {"path": "out.h5", "every": 5}
  })");
  EXPECT_EQ(s.name, "full");
  EXPECT_EQ(s.source, "t.json");
  EXPECT_FLOAT_EQ(s.physics.l0, 0.04f);
  EXPECT_FLOAT_EQ(s.physics.gravity.z, -9.81f);
  EXPECT_FLOAT_EQ(s.lattice_origin.x, 0.01f);
  EXPECT_TRUE(s.container.present);
  EXPECT_EQ(s.container.wall_layers, 3);
  EXPECT_FALSE(s.container.open_top);
  ASSERT_EQ(s.fluid.size(), 2u);
  EXPECT_TRUE(s.fluid[0].cut_obstacles);
  ASSERT_TRUE(s.fluid[0].velocity.has_value());
  EXPECT_FLOAT_EQ(s.fluid[0].velocity->value.x, 1.f);
  EXPECT_EQ(s.fluid[1].shape, FluidBlock::Shape::sphere);
  ASSERT_EQ(s.obstacles.size(), 3u);
  EXPECT_EQ(s.obstacles[1].shape, Obstacle::Shape::cylinder);
  EXPECT_FLOAT_EQ(s.obstacles[1].center.y, 0.5f);
  EXPECT_FLOAT_EQ(s.obstacles[1].z_max, 0.5f);
  EXPECT_EQ(s.obstacles[2].dummy_layers, 3);
  EXPECT_EQ(s.initial_velocity.seed, 18446744073709551615ull);
  ASSERT_TRUE(s.domain.has_value());
  EXPECT_EQ(s.solver.type, SolverSettings::Type::fgn);
  EXPECT_FLOAT_EQ(s.solver.mps.surface_beta, 0.95f);
  EXPECT_FALSE(s.solver.mps.cg_relative);
  EXPECT_EQ(s.solver.mps.cg_max_iterations, 50);
  EXPECT_TRUE(s.solver.mps.cg_warm_start);
  EXPECT_EQ(s.solver.fgn.model, "models/fgn.bin");
  EXPECT_EQ(s.run.steps, 1000);
  EXPECT_EQ(s.output.path, "out.h5");
  EXPECT_EQ(s.output.every, 5);
}

// Walls one particle thick (fluid passes between their particles) are named; two layers are not.
TEST(SceneParse, WallsOneParticleThickAreWarnedOf) {
  Scene s;
  s.source = "t.json";
  s.physics.l0 = 0.05f;
  s.container.present = true;
  s.container.interior = {{0, 0, 0}, {1, 1, 1}};
  EXPECT_TRUE(thin_wall_warnings(s).empty());
  Obstacle plate;
  plate.box = {{0.5f, 0.f, 0.f}, {0.55f, 1.f, 0.3f}};  // one l0 across x
  Obstacle slab = plate;
  slab.box.max.x = 0.6f;  // two l0
  Obstacle layer = slab;
  layer.wall_layers = 1;
  layer.dummy_layers = 0;
  Obstacle ball;
  ball.shape = Obstacle::Shape::sphere;
  ball.center = {0.5f, 0.5f, 0.5f};
  ball.radius = 0.08f;
  s.obstacles = {plate, slab, layer, ball};
  const std::vector<std::string> w = thin_wall_warnings(s);
  ASSERT_EQ(w.size(), 3u);
  EXPECT_NE(w[0].find("t.json: obstacles[0] (box): one particle thick (less than 2 l0 across x)"), std::string::npos)
      << w[0];
  EXPECT_NE(w[1].find("obstacles[2] (box): one particle layer"), std::string::npos) << w[1];
  EXPECT_NE(w[2].find("obstacles[3] (sphere)"), std::string::npos) << w[2];
  s.obstacles.clear();
  s.container.wall_layers = 1;
  s.container.dummy_layers = 0;
  ASSERT_EQ(thin_wall_warnings(s).size(), 1u);
  EXPECT_NE(thin_wall_warnings(s)[0].find("container"), std::string::npos);
}

TEST(SceneParse, DefaultsAndNameFromTheFileStem) {
  const Scene s = parse_scene(R"({"container": {"min": [0, 0, 0], "max": [1, 1, 1]}})", "some/dir/my_tank.json");
  EXPECT_EQ(s.name, "my_tank");
  EXPECT_FLOAT_EQ(s.physics.l0, 0.05f);
  EXPECT_FLOAT_EQ(s.physics.dt, 0.002f);
  EXPECT_EQ(s.container.wall_layers, 2);
  EXPECT_EQ(s.container.dummy_layers, 2);
  EXPECT_TRUE(s.container.open_top);
  EXPECT_EQ(s.solver.type, SolverSettings::Type::mps);
  EXPECT_FLOAT_EQ(s.solver.mps.re_laplacian, 3.1f);
  EXPECT_EQ(s.run.steps, 1000);
  EXPECT_EQ(s.output.every, 10);
  EXPECT_FALSE(s.domain.has_value());
}

TEST(SceneParse, ParticlesFileIsRelativeToTheSceneFolder) {
  const Scene s = load_scene(test::source_path("scenes/reference_dam_col_4k.json"));
  ASSERT_TRUE(s.particles_file.has_value());
  EXPECT_EQ(fs::path(*s.particles_file), fs::path(test::source_path("scenes/reference/dam_col_4k.npz")).lexically_normal());
}

struct ErrorCase {
  const char* what;
  const char* json;
  std::vector<const char*> expected;  // substrings of the message (besides the file name)
};

// One small scene per kind of mistake; parse_scene or build_particles must throw fgn::Error whose
// message names the file, the key path and the offending value.
const std::vector<ErrorCase>& error_cases() {
  static const std::string tank = R"("container": {"min": [0.025, 0.025, 0.025], "max": [1.025, 1.025, 1.025]})";
  static const std::vector<std::string> storage = {
      R"({"physics": {"l0": -0.05}, )" + tank + "}",
      R"({"physics": {"l0": 0}, )" + tank + "}",
      R"({"physics": {"dt": 0}, )" + tank + "}",
      R"({"physics": {"density": -1000}, )" + tank + "}",
      R"({"physics": {"viscosity": -1e-6}, )" + tank + "}",
      R"({"physics": {"l0": "0.05"}, )" + tank + "}",
      R"({"physics": {"gravity": [0, 0]}, )" + tank + "}",
      R"({"physics": {"l0": 1e39}, )" + tank + "}",
      R"({"physics": {"l00": 0.05}, )" + tank + "}",
      R"({"colour": "blue", )" + tank + "}",
      R"({"container": {"min": [0, 0, 0], "max": [1, 1, 1], "lid": true}})",
      R"({"container": {"min": [0, 0, 0], "max": [1, 0, 1]}})",
      R"({"container": {"min": [0, 0, 0]}})",
      R"({"container": {"min": [0, 0, 0], "max": [1, 1, 1], "wall_layers": 0}})",
      R"({"container": {"min": [0, 0, 0], "max": [1, 1, 1], "dummy_layers": -1}})",
      R"({"container": {"min": [0, 0, 0], "max": [1, 1, 1], "wall_layers": 1.5}})",
      R"({"container": {"min": [0, 0, 0], "max": [1, 1, 1], "open_top": 1}})",
      R"({"fluid": [{"min": [0, 0, 0], "max": [1, 1, 1]}, {"min": [2, 0, 0], "max": [1.5, 1, 1]}]})",
      R"({"fluid": [{"shape": "sphere", "center": [0, 0, 0], "radius": -1}]})",
      R"({"fluid": [{"shape": "sphere", "center": [0, 0, 0], "radius": 0}]})",
      R"({"fluid": [{"shape": "cube", "min": [0, 0, 0], "max": [1, 1, 1]}]})",
      R"({"fluid": [{"shape": "sphere", "min": [0, 0, 0], "radius": 1}]})",
      R"({"obstacles": [{"shape": "cylinder", "center": [0.5, 0.5], "radius": 0, "z": [0, 1]}]})",
      R"({"obstacles": [{"shape": "cylinder", "center": [0.5, 0.5], "radius": 0.2, "z": [1, 0]}]})",
      R"({"obstacles": [{"shape": "sphere", "center": [0.5, 0.5, 0.5], "radius": 0.2, "wall_layers": 0}]})",
      R"({"obstacles": [{"shape": "box", "min": [0, 0, 0], "max": [1, 1, 1], "dummy_layers": -2}]})",
      R"({)" + tank + R"(, "fluid": [{"min": [0.025, 0.025, 0.025], "max": [1.225, 0.525, 0.525]}]})",
      R"({)" + tank + R"(, "fluid": [{"min": [0.025, 0.025, 0.025], "max": [1.025, 1.025, 0.525]}],
          "obstacles": [{"min": [0.425, 0.425, 0.025], "max": [0.625, 0.625, 0.825]}]})",
      R"({)" + tank + R"(, "fluid": [{"min": [0.025, 0.025, 0.025], "max": [1.025, 1.025, 0.525]}],
          "obstacles": [{"shape": "cylinder", "center": [0.5, 0.5], "radius": 0.2, "z": [0.025, 0.825]}]})",
      R"({)" + tank + R"(, "fluid": [{"min": [0.025, 0.025, 0.025], "max": [1.025, 1.025, 0.525]},
                                     {"min": [0.425, 0.025, 0.425], "max": [0.625, 0.525, 0.625]}]})",
      R"({)" + tank + R"(, "fluid": [{"min": [0.51, 0.51, 0.51], "max": [0.52, 0.52, 0.52]}]})",
      R"({"name": "empty"})",
      R"({"run": {"steps": -1}, )" + tank + "}",
      R"({"output": {"every": 0}, )" + tank + "}",
      R"({"output": {"every": 2.5}, )" + tank + "}",
      R"({"solver": {"type": "sph"}, )" + tank + "}",
      R"({"solver": {"max_speed": 0}, )" + tank + "}",
      R"({"solver": {"mps": {"restitution": 1.2}}, )" + tank + "}",
      R"({"solver": {"mps": {"surface_beta": 0}}, )" + tank + "}",
      R"({"solver": {"mps": {"gamma": -0.1}}, )" + tank + "}",
      R"({"solver": {"mps": {"cg_tolerance": 0}}, )" + tank + "}",
      R"({"solver": {"mps": {"cg_max_iterations": 0}}, )" + tank + "}",
      R"({"solver": {"mps": {"re_laplacian": 0.5}}, )" + tank + "}",
      R"({"solver": {"fgn": {"model": 3}}, )" + tank + "}",
      R"({"initial_velocity": {"type": "uniform_random", "min": [1, 0, 0], "max": [0, 0, 0]}, )" + tank + "}",
      R"({"initial_velocity": {"type": "uniform_random", "min": [0, 0, 0], "max": [1, 0, 0], "seed": -3}, )" + tank + "}",
      R"({"initial_velocity": {"type": "constant", "seed": 3}, )" + tank + "}",
      R"({"domain": {"min": [0, 0, 0], "max": [0, 1, 1]}, )" + tank + "}",
      R"({"domain": {"min": [0, 0, 0], "max": [0.3, 0.3, 0.3]}, "fluid": [{"min": [0, 0, 0], "max": [0.5, 0.5, 0.5]}]})",
      R"({"particles_file": "", )" + tank + "}",
      R"({"particles_file": "x.npz", )" + tank + "}",
      R"({"particles_file": "does_not_exist.npz"})",
      R"({"container": {"min": [0, 0, 0], "max": [1, 1, 1]}, "container": {"min": [0, 0, 0], "max": [2, 1, 1]}})",
  };
  static const std::vector<ErrorCase> cases = {
      {"negative l0", storage[0].c_str(), {"physics.l0", "-0.05"}},
      {"zero l0", storage[1].c_str(), {"physics.l0", "positive", "got 0"}},
      {"zero dt", storage[2].c_str(), {"physics.dt", "got 0"}},
      {"negative density", storage[3].c_str(), {"physics.density", "-1000"}},
      {"negative viscosity", storage[4].c_str(), {"physics.viscosity", "-1e-06"}},
      {"wrong type", storage[5].c_str(), {"physics.l0", "number", "\"0.05\""}},
      {"short vector", storage[6].c_str(), {"physics.gravity", "[0,0]"}},
      {"float overflow", storage[7].c_str(), {"physics.l0", "1e+39"}},
      {"unknown key", storage[8].c_str(), {"physics.l00", "unknown key"}},
      {"unknown top key", storage[9].c_str(), {"colour", "unknown key"}},
      {"unknown container key", storage[10].c_str(), {"container.lid", "unknown key"}},
      {"flat container", storage[11].c_str(), {"container.max", "[1,0,1]"}},
      {"missing max", storage[12].c_str(), {"container.max", "missing"}},
      {"no wall layer", storage[13].c_str(), {"container.wall_layers", "got 0"}},
      {"negative dummy layers", storage[14].c_str(), {"container.dummy_layers", "got -1"}},
      {"fractional layers", storage[15].c_str(), {"container.wall_layers", "integer", "1.5"}},
      {"number for bool", storage[16].c_str(), {"container.open_top", "true or false", "got 1"}},
      {"fluid min > max", storage[17].c_str(), {"fluid[1].max", "[1.5,1,1]"}},
      {"negative radius", storage[18].c_str(), {"fluid[0].radius", "-1"}},
      {"zero radius", storage[19].c_str(), {"fluid[0].radius", "got 0"}},
      {"unknown shape", storage[20].c_str(), {"fluid[0].shape", "\"cube\""}},
      {"key of another shape", storage[21].c_str(), {"fluid[0].min", "unknown key"}},
      {"cylinder radius", storage[22].c_str(), {"obstacles[0].radius", "got 0"}},
      {"cylinder z", storage[23].c_str(), {"obstacles[0].z", "[1,0]"}},
      {"obstacle without walls", storage[24].c_str(), {"obstacles[0].wall_layers", "got 0"}},
      {"obstacle negative dummy", storage[25].c_str(), {"obstacles[0].dummy_layers", "-2"}},
      {"fluid outside the container", storage[26].c_str(), {"fluid[0]", "outside the container interior", "(1.05, 0.05, 0.05)"}},
      {"fluid in a box obstacle", storage[27].c_str(), {"fluid[0]", "obstacles[0]", "cut_obstacles"}},
      {"fluid in a cylinder", storage[28].c_str(), {"fluid[0]", "obstacles[0]", "cut_obstacles"}},
      {"fluid blocks overlap", storage[29].c_str(), {"fluid[1]", "fluid[0]", "(0.45, 0.05, 0.45)"}},
      {"fluid without lattice points", storage[30].c_str(), {"fluid[0]", "no lattice points"}},
      {"nothing to simulate", storage[31].c_str(), {"nothing to simulate"}},
      {"negative steps", storage[32].c_str(), {"run.steps", "-1"}},
      {"zero every", storage[33].c_str(), {"output.every", "got 0"}},
      {"fractional every", storage[34].c_str(), {"output.every", "2.5"}},
      {"unknown solver", storage[35].c_str(), {"solver.type", "\"sph\""}},
      {"zero max speed", storage[36].c_str(), {"solver.max_speed", "got 0"}},
      {"restitution > 1", storage[37].c_str(), {"solver.mps.restitution", "1.2"}},
      {"surface beta 0", storage[38].c_str(), {"solver.mps.surface_beta", "got 0"}},
      {"negative gamma", storage[39].c_str(), {"solver.mps.gamma", "-0.1"}},
      {"zero cg tolerance", storage[40].c_str(), {"solver.mps.cg_tolerance", "got 0"}},
      {"zero cg iterations", storage[41].c_str(), {"solver.mps.cg_max_iterations", "got 0"}},
      {"radius below l0", storage[42].c_str(), {"solver.mps.re_laplacian", "0.5"}},
      {"model not a string", storage[43].c_str(), {"solver.fgn.model", "string", "got 3"}},
      {"random max < min", storage[44].c_str(), {"initial_velocity.max", "[0,0,0]"}},
      {"negative seed", storage[45].c_str(), {"initial_velocity.seed", "-3"}},
      {"seed on a constant", storage[46].c_str(), {"initial_velocity.seed", "unknown key"}},
      {"flat domain", storage[47].c_str(), {"domain.max", "[0,1,1]"}},
      {"fluid outside the domain", storage[48].c_str(), {"domain", "fluid[0]", "outside"}},
      {"empty particles_file", storage[49].c_str(), {"particles_file", "empty"}},
      {"particles_file with geometry", storage[50].c_str(), {"container", "particles_file"}},
      {"particles_file missing", storage[51].c_str(), {"particles_file", "does_not_exist.npz"}},
      {"duplicate key", storage[52].c_str(), {"container", "duplicate key"}},
  };
  return cases;
}

TEST(SceneParse, EveryMistakeIsAnErrorNamingKeyPathAndValue) {
  for (const ErrorCase& c : error_cases()) {
    const std::string msg = error_of([&] { build(c.json); });
    EXPECT_EQ(msg.rfind("t.json: ", 0), 0u) << c.what << ": " << msg;
    for (const char* part : c.expected) EXPECT_NE(msg.find(part), std::string::npos) << c.what << ": " << msg;
  }
}

TEST(SceneParse, CutObstaclesRemovesTheOverlapInsteadOfFailing) {
  const std::string scene = R"({
    "container": {"min": [0.025, 0.025, 0.025], "max": [1.025, 1.025, 1.025]},
    "fluid": [{"min": [0.025, 0.025, 0.025], "max": [1.025, 1.025, 0.525], "cut_obstacles": true}],
    "obstacles": [{"min": [0.425, 0.425, 0.025], "max": [0.625, 0.625, 0.825]}]})";
  const HostParticles p = build(scene);
  // 20 × 20 × 10 lattice points minus the 4 × 4 × 10 inside the box (the box's particles sit exactly
  // there, the points around it are l0 away).
  EXPECT_EQ(p.counts().fluid, 20u * 20u * 10u - 4u * 4u * 10u);
  EXPECT_EQ(close_pairs(p, 0.5f * 0.05f), 0u);
}

TEST(SceneParse, MalformedJsonReportsThePosition) {
  const std::string msg = error_of([] { parse_scene("{\n  \"physics\": {\"l0\": 0.05,}\n}", "bad.json"); });
  EXPECT_NE(msg.find("bad.json"), std::string::npos) << msg;
  EXPECT_NE(msg.find("line 2"), std::string::npos) << msg;
  EXPECT_NE(msg.find("byte"), std::string::npos) << msg;
  const std::string overflow = error_of([] { parse_scene(R"({"physics": {"l0": 1e400}})", "big.json"); });
  EXPECT_NE(overflow.find("big.json"), std::string::npos) << overflow;
  EXPECT_NE(error_of([] { parse_scene("", "empty.json"); }).find("empty.json"), std::string::npos);
}

TEST(SceneParse, MissingFileNamesThePath) {
  const std::string msg = error_of([] { load_scene("no/such/scene.json"); });
  EXPECT_NE(msg.find("no/such/scene.json"), std::string::npos) << msg;
  EXPECT_NE(msg.find("not found"), std::string::npos) << msg;
}

TEST(SceneParse, AbsurdLatticeIsRefusedBeforeAllocating) {
  const std::string msg = error_of([] {
    build(R"({"physics": {"l0": 1e-5}, "fluid": [{"min": [0, 0, 0], "max": [10, 10, 10]}]})");
  });
  EXPECT_NE(msg.find("fluid[0]"), std::string::npos) << msg;
}

// --- geometry ----------------------------------------------------------------------------------------

TEST(SceneGeometry, HalfLatticeFacesHoldTheExpectedPoints) {
  const HostParticles p = build(R"({"fluid": [{"min": [0.025, 0.025, 0.025], "max": [0.525, 0.125, 0.075]}]})");
  ASSERT_EQ(p.counts().fluid, 10u * 2u * 1u);
  // Lattice order: z-major, then y, x fastest.
  EXPECT_NEAR(p.position[0].x, 0.05f, 1e-6f);
  EXPECT_NEAR(p.position[9].x, 0.50f, 1e-6f);
  EXPECT_NEAR(p.position[10].y, 0.10f, 1e-6f);
  EXPECT_NEAR(p.position[10].x, 0.05f, 1e-6f);
}

TEST(SceneGeometry, LatticeOriginShiftsEveryPoint) {
  const HostParticles p =
      build(R"({"lattice_origin": [0.01, 0.02, 0.03], "fluid": [{"min": [0, 0, 0], "max": [0.1, 0.1, 0.1]}]})");
  // Points 0.01, 0.06 on x; 0.02, 0.07 on y; 0.03, 0.08 on z.
  ASSERT_EQ(p.counts().fluid, 8u);
  EXPECT_NEAR(p.position[0].x, 0.01f, 1e-6f);
  EXPECT_NEAR(p.position[0].z, 0.03f, 1e-6f);
  EXPECT_NEAR(p.position[7].y, 0.07f, 1e-6f);
}

TEST(SceneGeometry, ContainerLayersMatchHandCount) {
  // Interior 3 × 2 × 2 lattice points, 1 wall + 1 dummy layer.
  const std::string box = R"("min": [0.025, 0.025, 0.025], "max": [0.175, 0.125, 0.125], "wall_layers": 1, "dummy_layers": 1)";
  // Open top: wall = 5·4·3 − 3·2·2 = 48 (floor plane and side ring up to the interior top),
  // dummy = 7·6·4 − 5·4·3 = 108.
  const ParticleCounts open = build(R"({"container": {)" + box + R"(, "open_top": true}})").counts();
  EXPECT_EQ(open.wall, 48u);
  EXPECT_EQ(open.dummy, 108u);
  // Closed: wall = 5·4·4 − 12 = 68, dummy = 7·6·6 − 5·4·4 = 172.
  const HostParticles closed = build(R"({"container": {)" + box + R"(, "open_top": false}})");
  EXPECT_EQ(closed.counts().wall, 68u);
  EXPECT_EQ(closed.counts().dummy, 172u);
  EXPECT_TRUE(closed.is_sorted_by_kind());
  // Layers at the right depth: the wall layer at 0.00 and 0.20 on x, dummy at −0.05 and 0.25.
  for (std::size_t i = 0; i < closed.size(); ++i) {
    const Vec3 x = closed.position[i];
    const bool outer = std::fabs(x.x + 0.05f) < 1e-6f || std::fabs(x.x - 0.25f) < 1e-6f || std::fabs(x.y + 0.05f) < 1e-6f ||
                       std::fabs(x.y - 0.20f) < 1e-6f || std::fabs(x.z + 0.05f) < 1e-6f || std::fabs(x.z - 0.20f) < 1e-6f;
    EXPECT_EQ(closed.kind[i], outer ? ParticleKind::dummy : ParticleKind::wall) << x.x << " " << x.y << " " << x.z;
  }
  // Default 2 + 2 layers: the formula the shipped-scene table uses.
  const ParticleCounts tank =
      build(R"({"container": {"min": [0.025, 0.025, 0.025], "max": [0.525, 0.325, 0.425]}})").counts();
  EXPECT_EQ(tank.wall, open_tank(10, 6, 8).wall);
  EXPECT_EQ(tank.dummy, open_tank(10, 6, 8).dummy);
}

TEST(SceneGeometry, BoxObstacleIsHollowBelowItsLayers) {
  // 6 × 6 × 6 points, 1 wall + 1 dummy: wall 216 − 64 = 152, dummy 64 − 8 = 56, the 2 × 2 × 2 core omitted.
  const ParticleCounts c =
      build(R"({"obstacles": [{"min": [0.025, 0.025, 0.025], "max": [0.325, 0.325, 0.325], "wall_layers": 1, "dummy_layers": 1}]})")
          .counts();
  EXPECT_EQ(c.wall, 152u);
  EXPECT_EQ(c.dummy, 56u);
  EXPECT_EQ(c.fluid, 0u);
}

TEST(SceneGeometry, SphereObstacleLayersByRadialDepth) {
  // Radius 2.5 l0 about a lattice point: points with i² + j² + k² < 6.25. Depth 2.5 − r (in l0):
  // layer 1 (wall) for r in (1.5, 2.5): |n|² = 3, 4, 5, 6 → 8 + 6 + 24 + 24 = 62; layer 2 (dummy) for
  // r in (0.5, 1.5]: |n|² = 1, 2 → 6 + 12 = 18; the centre (layer 3) is omitted.
  const ParticleCounts c =
      build(R"({"obstacles": [{"shape": "sphere", "center": [0.5, 0.5, 0.5], "radius": 0.125, "wall_layers": 1, "dummy_layers": 1}]})")
          .counts();
  EXPECT_EQ(c.wall, 62u);
  EXPECT_EQ(c.dummy, 18u);
}

TEST(SceneGeometry, CylinderRingsAndCaps) {
  const HostParticles p =
      build(R"({"obstacles": [{"shape": "cylinder", "center": [1.0, 1.0], "radius": 0.30, "z": [0.025, 1.275]}]})");
  EXPECT_EQ(p.counts().wall, cylinder_r030(25).wall);
  EXPECT_EQ(p.counts().dummy, cylinder_r030(25).dummy);
  // Points lie on the rings (r = 0.275 − 0.05 k) at lattice levels 0.05 … 1.25, none closer than ½ l0.
  for (const Vec3& x : p.position) {
    const double r = std::hypot(x.x - 1.0, x.y - 1.0);
    const double k = (0.275 - r) / 0.05;
    EXPECT_NEAR(k, std::round(k), 1e-4) << r;
    const double level = x.z / 0.05;
    EXPECT_NEAR(level, std::round(level), 1e-4);
    EXPECT_GE(x.z, 0.05f - 1e-6f);
    EXPECT_LE(x.z, 1.25f + 1e-6f);
  }
  EXPECT_EQ(close_pairs(p, 0.025f), 0u);
}

TEST(SceneGeometry, CylinderAgainstContainer) {
  // A cylinder cutting into the container's wall region: its dummy points closer than ½ l0 to a
  // container point are dropped, its wall points kept (the one documented case of close pairs).
  const std::string tank = R"("container": {"min": [0.025, 0.025, 0.025], "max": [1.025, 1.025, 1.025]})";
  const std::string cyl = R"("obstacles": [{"shape": "cylinder", "center": [0.05, 0.5], "radius": 0.3, "z": [0.025, 0.525]}])";
  const HostParticles alone = build("{" + cyl + "}");
  const HostParticles container = build("{" + tank + "}");
  const HostParticles both = build("{" + tank + ", " + cyl + "}");
  const ParticleCounts a = alone.counts(), c = container.counts(), b = both.counts();
  EXPECT_EQ(b.wall, a.wall + c.wall);
  EXPECT_LT(b.dummy, a.dummy + c.dummy);
  // Every cylinder dummy point that survived is at least ½ l0 from every container point (less the
  // builder's 10⁻⁴ l0 rounding tolerance: points at exactly ½ l0 are not "closer").
  const float half = 0.025f * (1.f - 1e-4f), half2 = half * half;
  std::size_t wall_close = 0;
  for (std::size_t i = 0; i < both.size(); ++i) {
    const Vec3 x = both.position[i];
    const double t[3] = {x.x / 0.05, x.y / 0.05, x.z / 0.05};
    const bool on_lattice = std::fabs(t[0] - std::round(t[0])) < 1e-3 && std::fabs(t[1] - std::round(t[1])) < 1e-3 &&
                            std::fabs(t[2] - std::round(t[2])) < 1e-3;
    if (on_lattice) continue;
    for (std::size_t j = 0; j < container.size(); ++j)
      if (distance2(x, container.position[j]) < half2) {
        EXPECT_EQ(both.kind[i], ParticleKind::wall);
        ++wall_close;
      }
  }
  EXPECT_GT(wall_close, 0u);
}

TEST(SceneGeometry, SharedLatticePointsAreMergedKeepingWall) {
  // The same 4 × 4 × 4 box twice: once 1 wall + 1 dummy (56 wall, 8 dummy), once all wall (64).
  const ParticleCounts c = build(R"({"obstacles": [
      {"min": [0.025, 0.025, 0.025], "max": [0.225, 0.225, 0.225], "wall_layers": 1, "dummy_layers": 1},
      {"min": [0.025, 0.025, 0.025], "max": [0.225, 0.225, 0.225], "wall_layers": 2, "dummy_layers": 0}]})")
                               .counts();
  EXPECT_EQ(c.wall, 64u);
  EXPECT_EQ(c.dummy, 0u);
  // An obstacle through the container wall shares its points with the wall: no duplicates.
  const HostParticles p = build(R"({"container": {"min": [0.025, 0.025, 0.025], "max": [1.025, 1.025, 1.025]},
      "obstacles": [{"min": [-0.175, 0.425, 0.025], "max": [0.225, 0.625, 0.425]}]})");
  EXPECT_EQ(close_pairs(p, 0.025f), 0u);
}

TEST(SceneGeometry, FluidSphereAndOrder) {
  // Radius 0.532 m about a lattice point at l0 = 0.05: the 5041 points with i² + j² + k² ≤ 113.
  const HostParticles p = build(R"({"fluid": [{"shape": "sphere", "center": [0.95, 0.90, 0.95], "radius": 0.532}]})");
  EXPECT_EQ(p.counts().fluid, 5041u);
  for (std::size_t i = 1; i < p.size(); ++i) {
    const Vec3 a = p.position[i - 1], b = p.position[i];
    ASSERT_TRUE(a.z < b.z || (a.z == b.z && (a.y < b.y || (a.y == b.y && a.x < b.x)))) << i;
  }
}

TEST(SceneGeometry, DomainDefaultsFromTheBoundary) {
  const Scene s = load_scene(test::source_path("scenes/dam_collapse_4k.json"));
  const HostParticles p = build_particles(s);
  const Aabb d = scene_domain(s, p);
  // Boundary bounds: x −0.15 … 2.20, y −0.15 … 1.20, z −0.15 … 2.10 (height 2.25); grown by 4 l0.
  EXPECT_NEAR(d.min.x, -0.35f, 1e-5f);
  EXPECT_NEAR(d.max.x, 2.40f, 1e-5f);
  EXPECT_NEAR(d.max.y, 1.40f, 1e-5f);
  EXPECT_NEAR(d.min.z, -0.35f, 1e-5f);
  EXPECT_NEAR(d.max.z, 2.10f + 2.25f, 1e-5f);
  // Fluid only: the fluid bounds grown by 10 l0; a given domain is returned as is.
  const Scene f = scene_from(R"({"fluid": [{"min": [0.025, 0.025, 0.025], "max": [0.125, 0.125, 0.125]}]})");
  const Aabb fd = scene_domain(f, build_particles(f));
  EXPECT_NEAR(fd.min.x, 0.05f - 0.5f, 1e-5f);
  EXPECT_NEAR(fd.max.z, 0.10f + 0.5f, 1e-5f);
  const Scene g = scene_from(R"({"domain": {"min": [-1, -2, -3], "max": [1, 2, 3]},
                                 "fluid": [{"min": [0.025, 0.025, 0.025], "max": [0.125, 0.125, 0.125]}]})");
  EXPECT_FLOAT_EQ(scene_domain(g, build_particles(g)).min.y, -2.f);
}

// --- initial velocity ----------------------------------------------------------------------------------

TEST(SceneVelocity, UniformRandomIsDeterministicAndInRange) {
  const std::string scene = R"({"fluid": [{"min": [0.025, 0.025, 0.025], "max": [0.525, 0.525, 0.525]}],
      "initial_velocity": {"type": "uniform_random", "min": [-1, 0, 2], "max": [1, 0.5, 2], "seed": 7}})";
  const HostParticles a = build(scene), b = build(scene);
  ASSERT_EQ(a.size(), 1000u);
  EXPECT_EQ(a.velocity.size(), b.velocity.size());
  for (std::size_t i = 0; i < a.size(); ++i) {
    ASSERT_TRUE(a.velocity[i] == b.velocity[i]) << i;
    const Vec3 v = a.velocity[i];
    ASSERT_TRUE(v.x >= -1.f && v.x < 1.f && v.y >= 0.f && v.y < 0.5f && v.z == 2.f) << i;
  }
  // The documented draw: u = (next() >> 11)·2⁻⁵³, component = min + (max − min)·u, x, y, z per particle.
  std::mt19937_64 rng(7);
  for (std::size_t i = 0; i < 3; ++i) {
    const double ux = static_cast<double>(rng() >> 11) * 0x1.0p-53;
    const double uy = static_cast<double>(rng() >> 11) * 0x1.0p-53;
    rng();
    EXPECT_EQ(a.velocity[i].x, static_cast<float>(-1.0 + 2.0 * ux));
    EXPECT_EQ(a.velocity[i].y, static_cast<float>(0.5 * uy));
  }
  // Another seed, other velocities; the mean of 1000 draws near the middle of the range.
  std::string other = scene;
  other.replace(other.find("\"seed\": 7"), 9, "\"seed\": 8");
  const HostParticles c = build(other);
  std::size_t same = 0;
  double mean = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    same += a.velocity[i] == c.velocity[i];
    mean += a.velocity[i].x;
  }
  EXPECT_EQ(same, 0u);
  EXPECT_NEAR(mean / 1000.0, 0.0, 0.1);  // σ of the mean: (2/√12)/√1000 ≈ 0.018
}

TEST(SceneVelocity, BlockVelocityOverridesTheScene) {
  const HostParticles p = build(R"({
      "fluid": [{"min": [0.025, 0.025, 0.025], "max": [0.125, 0.125, 0.125]},
                {"min": [1.025, 0.025, 0.025], "max": [1.125, 0.125, 0.125], "velocity": {"value": [0, 0, -3]}}],
      "initial_velocity": {"type": "constant", "value": [1, 2, 3]}})");
  ASSERT_EQ(p.size(), 16u);
  for (std::size_t i = 0; i < 8; ++i) EXPECT_TRUE(p.velocity[i] == (Vec3{1.f, 2.f, 3.f}));
  for (std::size_t i = 8; i < 16; ++i) EXPECT_TRUE(p.velocity[i] == (Vec3{0.f, 0.f, -3.f}));
}

// --- .npz ----------------------------------------------------------------------------------------------

TEST(SceneNpz, LoadsTheReferenceDamCollapse) {
  const HostParticles p = load_npz_particles(test::source_path("scenes/reference/dam_col_4k.npz"));
  const ParticleCounts c = p.counts();
  EXPECT_EQ(c.fluid, 4000u);
  EXPECT_EQ(c.wall, 12740u);
  EXPECT_EQ(c.dummy, 15796u);
  EXPECT_TRUE(p.is_sorted_by_kind());
  // The file stores pos in Fortran order; reading it as C order would scramble the axes.
  Vec3 lo{1e9f, 1e9f, 1e9f}, hi{-1e9f, -1e9f, -1e9f};
  for (std::size_t i = c.boundary(); i < p.size(); ++i) {
    lo = {std::min(lo.x, p.position[i].x), std::min(lo.y, p.position[i].y), std::min(lo.z, p.position[i].z)};
    hi = {std::max(hi.x, p.position[i].x), std::max(hi.y, p.position[i].y), std::max(hi.z, p.position[i].z)};
  }
  EXPECT_NEAR(lo.x, 0.05f, 1e-6f);
  EXPECT_NEAR(hi.x, 0.50f, 1e-6f);
  EXPECT_NEAR(hi.y, 1.00f, 1e-6f);
  EXPECT_NEAR(hi.z, 1.00f, 1e-6f);
  for (const Vec3& v : p.velocity) ASSERT_TRUE(v == Vec3{});

  const ParticleCounts w = load_npz_particles(test::source_path("scenes/reference/water_box.npz")).counts();
  EXPECT_EQ(w.fluid, 9000u);
  EXPECT_EQ(w.wall, 23560u);
  EXPECT_EQ(w.dummy, 28296u);
}

TEST(SceneLatticeConstants, ReferenceDamCollapse) {
  const HostParticles p = load_npz_particles(test::source_path("scenes/reference/dam_col_4k.npz"));
  const LatticeConstants k = compute_lattice_constants(p, 0.05f);
  // Reference §11 (an independent float32 re-implementation on this file): n0 14.418586, n0_lap 54.321235.
  EXPECT_NEAR(k.n0, 14.4186, 1e-3);
  EXPECT_NEAR(k.n0_lap, 54.3212, 1e-3);
  // Textbook λ = Σ r² w / Σ w (DESIGN.md §3): 3.243422 l0² on a perfect lattice. The reference code's
  // λ = 0.0325840 m² (= 13.03 l0²) is max Σ r² / n0_lap without the weight in the numerator (reference
  // §2.2, defect 4); this project does not reproduce it.
  EXPECT_NEAR(k.lambda / (0.05 * 0.05), 3.243422, 1e-3);
  EXPECT_GE(k.reference_particle, p.counts().boundary());
  EXPECT_EQ(p.kind[k.reference_particle], ParticleKind::fluid);
}

TEST(SceneLatticeConstants, PerfectLatticeValues) {
  // One fluid particle in the middle of a 9 × 9 × 9 lattice block, the rest wall.
  HostParticles p;
  const float l0 = 0.02f;
  for (int k = -4; k <= 4; ++k)
    for (int j = -4; j <= 4; ++j)
      for (int i = -4; i <= 4; ++i)
        p.push_back({i * l0, j * l0, k * l0}, {}, (i | j | k) == 0 ? ParticleKind::fluid : ParticleKind::wall);
  p.sort_by_kind();
  const LatticeConstants c = compute_lattice_constants(p, l0);
  EXPECT_NEAR(c.n0, 14.418575, 1e-4);
  EXPECT_NEAR(c.n0_lap, 54.321209, 1e-4);
  EXPECT_NEAR(c.lambda / (l0 * l0), 3.243422, 1e-4);
  EXPECT_EQ(c.reference_particle, p.size() - 1);
  EXPECT_THROW(compute_lattice_constants(HostParticles{}, l0), Error);
}

// A minimal zip writer (stored or deflated entries) for the reader's tests.
struct ZipItem {
  std::string name;
  std::vector<unsigned char> data;
  bool deflate = false;
};

void put(std::vector<unsigned char>& out, std::uint64_t v, int bytes) {
  for (int b = 0; b < bytes; ++b) out.push_back(static_cast<unsigned char>(v >> (8 * b)));
}

std::vector<unsigned char> zip_archive(const std::vector<ZipItem>& items) {
  std::vector<unsigned char> out, dir;
  for (const ZipItem& it : items) {
    std::vector<unsigned char> body = it.data;
    if (it.deflate) {
      z_stream z{};
      deflateInit2(&z, Z_BEST_COMPRESSION, Z_DEFLATED, -15, 8, Z_DEFAULT_STRATEGY);
      body.assign(deflateBound(&z, static_cast<uLong>(it.data.size())), 0);
      z.next_in = const_cast<Bytef*>(it.data.data());
      z.avail_in = static_cast<uInt>(it.data.size());
      z.next_out = body.data();
      z.avail_out = static_cast<uInt>(body.size());
      EXPECT_EQ(deflate(&z, Z_FINISH), Z_STREAM_END);
      body.resize(z.total_out);
      deflateEnd(&z);
    }
    const auto crc = crc32(0L, it.data.data(), static_cast<uInt>(it.data.size()));
    const std::uint64_t offset = out.size();
    const auto header = [&](std::vector<unsigned char>& h, bool central) {
      put(h, central ? 0x02014b50u : 0x04034b50u, 4);
      if (central) put(h, 20, 2);
      put(h, 20, 2);
      put(h, 0, 2);
      put(h, it.deflate ? 8 : 0, 2);
      put(h, 0, 4);  // time, date
      put(h, crc, 4);
      put(h, body.size(), 4);
      put(h, it.data.size(), 4);
      put(h, it.name.size(), 2);
      put(h, 0, 2);
      if (central) {
        put(h, 0, 2);
        put(h, 0, 2);
        put(h, 0, 2);
        put(h, 0, 4);
        put(h, offset, 4);
      }
      h.insert(h.end(), it.name.begin(), it.name.end());
    };
    header(out, false);
    out.insert(out.end(), body.begin(), body.end());
    header(dir, true);
  }
  const std::uint64_t dir_offset = out.size();
  out.insert(out.end(), dir.begin(), dir.end());
  put(out, 0x06054b50u, 4);
  put(out, 0, 4);
  put(out, items.size(), 2);
  put(out, items.size(), 2);
  put(out, dir.size(), 4);
  put(out, dir_offset, 4);
  put(out, 0, 2);
  return out;
}

std::vector<unsigned char> npy(const std::string& descr, bool fortran, const std::string& shape, const void* data,
                               std::size_t bytes) {
  std::string header = "{'descr': '" + descr + "', 'fortran_order': " + (fortran ? "True" : "False") +
                       ", 'shape': " + shape + ", }";
  while ((10 + header.size() + 1) % 64 != 0) header += ' ';
  header += '\n';
  std::vector<unsigned char> out = {0x93, 'N', 'U', 'M', 'P', 'Y', 1, 0};
  put(out, header.size(), 2);
  out.insert(out.end(), header.begin(), header.end());
  const auto* p = static_cast<const unsigned char*>(data);
  out.insert(out.end(), p, p + bytes);
  return out;
}

void write_file(const fs::path& path, const std::vector<unsigned char>& bytes) {
  std::ofstream f(path, std::ios::binary);
  f.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
}

TEST(SceneNpz, ReadsDeflatedCOrderAndConvertedTypes) {
  // Three particles in C order as float64, ptype int32, deflated, no vel array.
  const double pos[9] = {0.0, 0.1, 0.2, 1.0, 1.1, 1.2, 2.0, 2.1, 2.2};
  const std::int32_t type[3] = {1, 3, 2};
  const fs::path dir = temp_dir();
  write_file(dir / "c.npz", zip_archive({{"pos.npy", npy("<f8", false, "(3, 3)", pos, sizeof pos), true},
                                         {"ptype.npy", npy("<i4", false, "(3,)", type, sizeof type), true}}));
  const HostParticles p = load_npz_particles((dir / "c.npz").string());
  ASSERT_EQ(p.size(), 3u);
  // Sorted dummy, wall, fluid: the dummy (particle 1), the wall (2), the fluid (0).
  EXPECT_EQ(p.kind[0], ParticleKind::dummy);
  EXPECT_FLOAT_EQ(p.position[0].x, 1.0f);
  EXPECT_FLOAT_EQ(p.position[0].z, 1.2f);
  EXPECT_EQ(p.kind[1], ParticleKind::wall);
  EXPECT_FLOAT_EQ(p.position[1].y, 2.1f);
  EXPECT_EQ(p.kind[2], ParticleKind::fluid);
  EXPECT_FLOAT_EQ(p.position[2].z, 0.2f);
  EXPECT_TRUE(p.velocity[2] == Vec3{});

  // Fortran order: columns contiguous.
  const float fpos[6] = {0.f, 1.f, 10.f, 11.f, 20.f, 21.f};  // x of both, then y, then z
  const float fvel[6] = {0.f, 0.f, 0.f, 0.f, 5.f, 6.f};
  const std::int64_t ftype[2] = {1, 1};
  write_file(dir / "f.npz", zip_archive({{"pos.npy", npy("<f4", true, "(2, 3)", fpos, sizeof fpos)},
                                         {"vel.npy", npy("<f4", true, "(2, 3)", fvel, sizeof fvel), true},
                                         {"ptype.npy", npy("<i8", false, "(2,)", ftype, sizeof ftype)}}));
  const HostParticles f = load_npz_particles((dir / "f.npz").string());
  ASSERT_EQ(f.size(), 2u);
  EXPECT_TRUE(f.position[1] == (Vec3{1.f, 11.f, 21.f}));
  EXPECT_TRUE(f.velocity[1] == (Vec3{0.f, 0.f, 6.f}));
  fs::remove_all(dir);
}

TEST(SceneNpz, CorruptOrWrongFilesAreErrorsNeverCrashes) {
  const fs::path dir = temp_dir();
  std::ifstream in(test::source_path("scenes/reference/dam_col_4k.npz"), std::ios::binary);
  const std::vector<unsigned char> good((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  ASSERT_GT(good.size(), 100000u);
  const auto expect_error = [&](const std::vector<unsigned char>& bytes, const std::string& what) {
    const fs::path f = dir / "bad.npz";
    write_file(f, bytes);
    const std::string msg = error_of([&] { load_npz_particles(f.string()); });
    EXPECT_NE(msg.find("bad.npz"), std::string::npos) << what << ": " << msg;
  };
  expect_error({}, "empty file");
  expect_error({'h', 'e', 'l', 'l', 'o'}, "not a zip");
  for (std::size_t n : {std::size_t{10}, std::size_t{30}, std::size_t{1000}, good.size() / 2, good.size() - 23,
                        good.size() - 1})
    expect_error(std::vector<unsigned char>(good.begin(), good.begin() + static_cast<std::ptrdiff_t>(n)),
                 detail::concat("truncated to ", n));
  // A flipped byte in the middle of pos.npy's data: the CRC catches it.
  std::vector<unsigned char> flipped = good;
  flipped[500000] ^= 0x40;
  expect_error(flipped, "flipped byte");
  // Random bytes behind a valid-looking end record.
  std::mt19937 rng(3);
  std::vector<unsigned char> noise(4096);
  for (auto& b : noise) b = static_cast<unsigned char>(rng());
  const std::vector<unsigned char> tail(good.end() - 22, good.end());
  noise.insert(noise.end(), tail.begin(), tail.end());
  expect_error(noise, "noise");

  // Well-formed archives with wrong contents.
  const float pos[6] = {0, 0, 0, 1, 1, 1};
  const std::int64_t type_bad[2] = {1, 7};
  const std::int64_t type_ok[2] = {1, 2};
  expect_error(zip_archive({{"ptype.npy", npy("<i8", false, "(2,)", type_ok, sizeof type_ok)}}), "no pos");
  expect_error(zip_archive({{"pos.npy", npy("<f4", false, "(3, 2)", pos, sizeof pos)},
                            {"ptype.npy", npy("<i8", false, "(2,)", type_ok, sizeof type_ok)}}),
               "pos shape");
  expect_error(zip_archive({{"pos.npy", npy("<f4", false, "(2, 3)", pos, sizeof pos)},
                            {"ptype.npy", npy("<i8", false, "(2,)", type_bad, sizeof type_bad)}}),
               "ptype 7");
  expect_error(zip_archive({{"pos.npy", npy(">f4", false, "(2, 3)", pos, sizeof pos)},
                            {"ptype.npy", npy("<i8", false, "(2,)", type_ok, sizeof type_ok)}}),
               "big-endian");
  expect_error(zip_archive({{"pos.npy", npy("<f4", false, "(2, 3)", pos, sizeof pos - 4)},
                            {"ptype.npy", npy("<i8", false, "(2,)", type_ok, sizeof type_ok)}}),
               "short data");
  expect_error(zip_archive({{"pos.npy", npy("<c8", false, "(2, 3)", pos, sizeof pos)},
                            {"ptype.npy", npy("<i8", false, "(2,)", type_ok, sizeof type_ok)}}),
               "complex dtype");

  EXPECT_NE(error_of([&] { load_npz_particles((dir / "missing.npz").string()); }).find("missing.npz"), std::string::npos);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace fgn
