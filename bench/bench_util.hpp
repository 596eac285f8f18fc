// Helpers shared by the benchmark executables.
#pragma once

#include <benchmark/benchmark.h>

#include <cmath>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <stdexcept>
#include <string>
#include <vector>

#include "fgn/backend.hpp"
#include "fgn/build_info.hpp"
#include "fgn/vec3.hpp"

namespace fgn::bench {

// Adds the machine to the benchmark context so every report names the device and the build.
inline void describe_machine() {
  benchmark::AddCustomContext("fgn_cpu", device_description(Backend::cpu));
  benchmark::AddCustomContext("fgn_gpu", cuda_device_available() ? device_description(Backend::cuda) : "none");
  benchmark::AddCustomContext("fgn_build_type", build_type());
}

// False (with a message) for a build that is not optimised: its timings are no benchmark.
inline bool benchmark_build() {
  if (optimised_build()) return true;
  std::fprintf(stderr, "refusing to benchmark a %s build\n", build_type());
  return false;
}

// Runs a benchmark program's body. An error (a missing or bad scene or model, a backend that is not
// there, an option value that is no number) is printed after the program's name and gives exit
// status 2, as the fgn command's bad input does, instead of an abort.
template <class Body>
int run_guarded(const char* program, Body&& body) {
  try {
    return body();
  } catch (const std::exception& e) {
    std::fprintf(stderr, "%s: %s\n", program, e.what());
    return 2;
  }
}

// An option's whole-number value, at least `least`; anything else is an error naming the option.
inline int parse_count(const std::string& option, const std::string& value, int least) {
  std::size_t used = 0;
  int v = least - 1;
  try {
    v = std::stoi(value, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used != value.size() || v < least)
    throw std::invalid_argument(option + " expects a whole number >= " + std::to_string(least) + ", got '" + value + "'");
  return v;
}

// A report path whose folder does not exist is an error before the benchmark runs, not after.
inline void check_report_path(const std::string& path) {
  if (path.empty()) return;
  const std::filesystem::path folder = std::filesystem::path(path).parent_path();
  if (!folder.empty() && !std::filesystem::is_directory(folder))
    throw std::invalid_argument("--json " + path + ": the folder " + folder.string() + " does not exist");
}

// The items of a comma-separated list ("a.json,b.json").
inline std::vector<std::string> split_list(const std::string& s) {
  std::vector<std::string> out;
  std::size_t start = 0;
  while (start <= s.size()) {
    const std::size_t comma = s.find(',', start);
    out.push_back(s.substr(start, comma == std::string::npos ? std::string::npos : comma - start));
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  return out;
}

inline bool backend_usable(Backend b) { return b == Backend::cpu || cuda_device_available(); }

// n ≈ side³ points on a cubic lattice of spacing l0.
inline std::vector<Vec3> cubic_lattice(std::size_t n, float l0) {
  const int side = static_cast<int>(std::lround(std::cbrt(static_cast<double>(n))));
  std::vector<Vec3> p;
  p.reserve(static_cast<std::size_t>(side) * side * side);
  for (int k = 0; k < side; ++k)
    for (int j = 0; j < side; ++j)
      for (int i = 0; i < side; ++i) p.push_back({i * l0, j * l0, k * l0});
  return p;
}

}  // namespace fgn::bench
