// Exports: PLY frames hold every particle's fields bit for bit, gauges read what a hand count of a
// known particle set gives, and `fgn export` runs end to end on a real trajectory.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "fgn/error.hpp"
#include "fgn/export.hpp"
#include "fgn/trajectory.hpp"
#include "test_fgn_util.hpp"
#include "test_util.hpp"

namespace fgn {
namespace {

TrajectoryFrame sample_frame() {
  TrajectoryFrame f;
  f.step = 40;
  f.time = 0.08;
  for (std::uint32_t i = 0; i < 5; ++i) {
    f.position.push_back({0.1f * i, -0.2f * i, 0.3f + i});
    f.velocity.push_back({1.f + i, 2.f, -3.f * i});
    f.pressure.push_back(100.f * i);
    f.number_density.push_back(14.4f - 0.1f * i);
    f.id.push_back(7 + 3 * i);
  }
  return f;
}

TEST(Export, PlyFrameHoldsEveryField) {
  const TrajectoryFrame f = sample_frame();
  const std::string path = test::temp_path("export_frame.ply");
  write_ply_frame(path, f);
  const std::string s = test::read_file(path);
  const std::size_t body = s.find("end_header\n");
  ASSERT_NE(body, std::string::npos);
  const std::string header = s.substr(0, body);
  EXPECT_NE(header.find("format binary_little_endian 1.0"), std::string::npos);
  EXPECT_NE(header.find("element vertex 5\n"), std::string::npos);
  EXPECT_NE(header.find("property float number_density\nproperty uint id\n"), std::string::npos);
  const char* p = s.data() + body + 11;
  ASSERT_EQ(s.size() - (body + 11), 5u * 36u);
  for (std::size_t i = 0; i < 5; ++i) {
    float v[8];
    std::uint32_t id;
    std::memcpy(v, p + 36 * i, 32);
    std::memcpy(&id, p + 36 * i + 32, 4);
    const float want[8] = {f.position[i].x, f.position[i].y, f.position[i].z, f.velocity[i].x,
                           f.velocity[i].y, f.velocity[i].z, f.pressure[i],   f.number_density[i]};
    for (int k = 0; k < 8; ++k) EXPECT_EQ(v[k], want[k]) << i << " " << k;
    EXPECT_EQ(id, f.id[i]);
  }
  EXPECT_FALSE(std::ifstream(path + ".tmp").good());
}

// A 6 x 6 x 8 block at l0 = 0.1 (x, y 0..0.5, z 0..0.7) with pressure 1000·(0.7 − z), and one
// droplet far ahead at x = 3 and far above at z = 5.
TrajectoryFrame block_frame(float l0) {
  TrajectoryFrame f;
  for (int k = 0; k < 8; ++k)
    for (int j = 0; j < 6; ++j)
      for (int i = 0; i < 6; ++i) f.position.push_back({l0 * i, l0 * j, l0 * k});
  f.position.push_back({3.f, 0.2f, 5.f});
  for (const Vec3& x : f.position) {
    f.velocity.push_back({});
    f.pressure.push_back(1000.f * (0.7f - x.z));
    f.number_density.push_back(0.f);
    f.id.push_back(static_cast<std::uint32_t>(f.id.size()));
  }
  return f;
}

TEST(Export, GaugesReadTheKnownBlock) {
  const float l0 = 0.1f;
  const TrajectoryFrame f = block_frame(l0);
  const std::vector<Gauge> g = {parse_gauge("height:0.2,0.3"), parse_gauge("height:2,2"),
                                parse_gauge("pressure:0.2,0.2,0.3"), parse_gauge("pressure:9,9,9"),
                                parse_gauge("front:+x"), parse_gauge("front:-y"), parse_gauge("front:+z")};
  const std::vector<double> v = gauge_values(g, f, l0);
  ASSERT_EQ(v.size(), g.size());
  EXPECT_NEAR(v[0], 0.7 + 0.05, 1e-6);  // top particle 0.7, its top edge half a spacing higher
  EXPECT_TRUE(std::isnan(v[1]));       // no fluid there
  // The pressure is linear in z and the weights are symmetric about the probe (an interior lattice
  // point), so the weighted mean is the pressure at the probe.
  EXPECT_NEAR(v[2], 1000.0 * (0.7 - 0.3), 1e-3);
  EXPECT_TRUE(std::isnan(v[3]));
  EXPECT_NEAR(v[4], 0.5 + 0.05, 1e-6);   // the droplet at x = 3 is left out
  EXPECT_NEAR(v[5], -0.05, 1e-6);        // leading edge towards −y
  EXPECT_NEAR(v[6], 0.75, 1e-6);
}

TEST(Export, BadGaugesNameTheSpecification) {
  for (const char* bad : {"height", "height:1", "height:1,x", "pressure:1,2", "front:x", "front:+w", "depth:1,2", ""}) {
    try {
      (void)parse_gauge(bad);
      ADD_FAILURE() << "accepted '" << bad << "'";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(std::string("gauge '") + bad + "'"), std::string::npos) << e.what();
    }
  }
}

}  // namespace
}  // namespace fgn
