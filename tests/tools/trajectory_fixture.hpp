// Deterministic trajectory content shared by the trajectory tests and their helper process
// (tests/tools/trajectory_writer.cpp): the test recomputes what the helper wrote from the frame
// index alone.
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstring>

#include "fgn/particles.hpp"
#include "fgn/trajectory.hpp"

namespace fgn::test {

inline std::uint64_t splitmix64(std::uint64_t x) {
  x += 0x9e3779b97f4a7c15ull;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
  return x ^ (x >> 31);
}

// A float of every sign and a wide range of exponents, taken from hash bits (finite: exponent field
// kept below 255), so the round trip is checked on arbitrary bit patterns, not on round numbers.
inline float hashed_float(std::uint64_t key) {
  std::uint32_t bits = static_cast<std::uint32_t>(splitmix64(key) >> 32);
  if (((bits >> 23) & 0xffu) == 0xffu) bits &= ~(1u << 30);
  float f;
  std::memcpy(&f, &bits, sizeof f);
  return f;
}

// Particle count of frame k: varies from frame to frame, sometimes crossing a chunk boundary of a
// small chunk size and sometimes zero.
inline std::size_t fixture_frame_size(std::size_t k) {
  if (k % 7 == 3) return 0;
  return 5 + static_cast<std::size_t>(splitmix64(k * 31 + 7) % 120);
}

inline TrajectoryFrame fixture_frame(std::size_t k) {
  TrajectoryFrame f;
  f.step = static_cast<std::int64_t>(10 * k);
  f.time = 0.002 * static_cast<double>(10 * k);
  const std::size_t n = fixture_frame_size(k);
  const std::uint64_t base = static_cast<std::uint64_t>(k) << 32;
  for (std::size_t i = 0; i < n; ++i) {
    const std::uint64_t key = (base + i) * 16;
    f.position.push_back({hashed_float(key + 0), hashed_float(key + 1), hashed_float(key + 2)});
    f.velocity.push_back({hashed_float(key + 3), hashed_float(key + 4), hashed_float(key + 5)});
    f.pressure.push_back(hashed_float(key + 6));
    f.number_density.push_back(hashed_float(key + 7));
    f.id.push_back(static_cast<std::uint32_t>(splitmix64(key + 8)));
  }
  return f;
}

inline TrajectoryMetadata fixture_metadata() {
  TrajectoryMetadata m;
  m.scene = "dam break \"fixture\" <test> & ünïcode";
  m.solver = "mps";
  m.backend = "cpu";
  m.git_commit = "0123456789ab";
  m.l0 = 0.025;
  m.dt = 1.0 / 3.0 * 1e-3;
  m.density = 998.2;
  m.viscosity = 1.004e-6;
  m.gravity = {0.f, -0.5f, -9.80665f};
  return m;
}

// Dummy, wall and fluid particles mixed; the writer keeps the non-fluid ones in order.
inline HostParticles fixture_boundary() {
  HostParticles p;
  for (int i = 0; i < 40; ++i) {
    const ParticleKind kind = i % 5 == 0 ? ParticleKind::fluid : (i % 3 == 0 ? ParticleKind::wall : ParticleKind::dummy);
    p.push_back({hashed_float(1000 + 3 * i), hashed_float(1001 + 3 * i), hashed_float(1002 + 3 * i)},
                {1.f, 2.f, 3.f}, kind);
  }
  return p;
}

inline bool same_bits(const void* a, const void* b, std::size_t bytes) {
  return bytes == 0 || std::memcmp(a, b, bytes) == 0;
}

// Bit-for-bit equality of two frames.
inline bool frames_identical(const TrajectoryFrame& a, const TrajectoryFrame& b) {
  const std::size_t n = a.size();
  return a.step == b.step && same_bits(&a.time, &b.time, sizeof a.time) && b.size() == n &&
         b.velocity.size() == n && b.pressure.size() == n && b.number_density.size() == n && b.id.size() == n &&
         a.velocity.size() == n && a.pressure.size() == n && a.number_density.size() == n && a.id.size() == n &&
         same_bits(a.position.data(), b.position.data(), n * sizeof(Vec3)) &&
         same_bits(a.velocity.data(), b.velocity.data(), n * sizeof(Vec3)) &&
         same_bits(a.pressure.data(), b.pressure.data(), n * sizeof(float)) &&
         same_bits(a.number_density.data(), b.number_density.data(), n * sizeof(float)) &&
         same_bits(a.id.data(), b.id.data(), n * sizeof(std::uint32_t)) &&
         a.boundary_position.size() == b.boundary_position.size() &&
         same_bits(a.boundary_position.data(), b.boundary_position.data(), a.boundary_position.size() * sizeof(Vec3));
}

}  // namespace fgn::test
