// Helpers shared by the tests: the backends to run each case on, and reference algorithms.
#pragma once

#include <gtest/gtest.h>

#include <algorithm>
#include <fstream>
#include <sstream>
#include <random>
#include <string>
#include <vector>

#include "fgn/backend.hpp"
#include "fgn/vec3.hpp"

namespace fgn::test {

// Skips the current test with a reason when no GPU is usable.
#define FGN_REQUIRE_CUDA()                                                                     \
  do {                                                                                         \
    if (!::fgn::cuda_device_available())                                                       \
      GTEST_SKIP() << (::fgn::cuda_compiled() ? "no usable CUDA GPU on this machine"            \
                                              : "this build has no CUDA backend");            \
  } while (0)

inline std::string source_path(const std::string& rel) { return std::string(FGN_SOURCE_DIR) + "/" + rel; }

// The whole content of a file ("" when it cannot be read).
inline std::string read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

inline std::vector<Vec3> random_points(std::size_t n, Vec3 lo, Vec3 hi, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> ux(lo.x, hi.x), uy(lo.y, hi.y), uz(lo.z, hi.z);
  std::vector<Vec3> p(n);
  for (auto& x : p) x = {ux(rng), uy(rng), uz(rng)};
  return p;
}

inline std::vector<Vec3> lattice_points(int nx, int ny, int nz, float spacing, Vec3 origin = {}) {
  std::vector<Vec3> p;
  p.reserve(static_cast<std::size_t>(nx) * ny * nz);
  for (int k = 0; k < nz; ++k)
    for (int j = 0; j < ny; ++j)
      for (int i = 0; i < nx; ++i) p.push_back({origin.x + i * spacing, origin.y + j * spacing, origin.z + k * spacing});
  return p;
}

inline void sort_rows(std::vector<std::vector<std::uint32_t>>& rows) {
  for (auto& r : rows) std::sort(r.begin(), r.end());
}

}  // namespace fgn::test
