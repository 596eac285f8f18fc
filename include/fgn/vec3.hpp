// Small vector types shared by host and device code (no CUDA types in this header).
#pragma once

#include <cmath>
#include <cstdint>
#include <cstring>

#include "fgn/config.hpp"

namespace fgn {

struct Vec3 {
  float x = 0.f, y = 0.f, z = 0.f;
};

// 16-byte vector: positions of binned points carry their particle index in w (see float_from_bits),
// so one aligned 16-byte load fetches both.
struct alignas(16) Float4 {
  float x = 0.f, y = 0.f, z = 0.f, w = 0.f;
};

FGN_HD FGN_FORCEINLINE Vec3 operator+(Vec3 a, Vec3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
FGN_HD FGN_FORCEINLINE Vec3 operator-(Vec3 a, Vec3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
FGN_HD FGN_FORCEINLINE Vec3 operator-(Vec3 a) { return {-a.x, -a.y, -a.z}; }
FGN_HD FGN_FORCEINLINE Vec3 operator*(float s, Vec3 a) { return {s * a.x, s * a.y, s * a.z}; }
FGN_HD FGN_FORCEINLINE Vec3 operator*(Vec3 a, float s) { return {s * a.x, s * a.y, s * a.z}; }
FGN_HD FGN_FORCEINLINE Vec3& operator+=(Vec3& a, Vec3 b) {
  a.x += b.x;
  a.y += b.y;
  a.z += b.z;
  return a;
}
FGN_HD FGN_FORCEINLINE Vec3& operator-=(Vec3& a, Vec3 b) {
  a.x -= b.x;
  a.y -= b.y;
  a.z -= b.z;
  return a;
}
FGN_HD FGN_FORCEINLINE float dot(Vec3 a, Vec3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
FGN_HD FGN_FORCEINLINE float norm2(Vec3 a) { return dot(a, a); }
FGN_HD FGN_FORCEINLINE float norm(Vec3 a) { return std::sqrt(norm2(a)); }
FGN_HD FGN_FORCEINLINE bool operator==(Vec3 a, Vec3 b) { return a.x == b.x && a.y == b.y && a.z == b.z; }

FGN_HD FGN_FORCEINLINE Vec3 xyz(Float4 p) { return {p.x, p.y, p.z}; }

// Squared distance with a fixed rounding sequence, ((dx² + dy²) + dz²), each operation rounded
// separately on both backends (no fused multiply-add), so that the neighbour predicate
// `distance2 < r²` gives the same answer on the CPU and the GPU.
FGN_HD FGN_FORCEINLINE float distance2(Vec3 a, Vec3 b) {
  const float dx = a.x - b.x, dy = a.y - b.y, dz = a.z - b.z;
#if defined(__CUDA_ARCH__)
  return __fadd_rn(__fadd_rn(__fmul_rn(dx, dx), __fmul_rn(dy, dy)), __fmul_rn(dz, dz));
#else
  return (dx * dx + dy * dy) + dz * dz;
#endif
}

// A 32-bit integer stored in the bits of a float (carried in Float4::w).
FGN_HD FGN_FORCEINLINE float float_from_bits(std::uint32_t u) {
#if defined(__CUDA_ARCH__)
  return __uint_as_float(u);
#else
  float f;
  std::memcpy(&f, &u, sizeof f);
  return f;
#endif
}
FGN_HD FGN_FORCEINLINE std::uint32_t bits_from_float(float f) {
#if defined(__CUDA_ARCH__)
  return __float_as_uint(f);
#else
  std::uint32_t u;
  std::memcpy(&u, &f, sizeof u);
  return u;
#endif
}

}  // namespace fgn
