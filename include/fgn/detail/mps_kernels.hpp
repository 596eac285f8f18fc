// Formulas of the MPS method (Koshizuka & Oka 1996; DESIGN.md §3), written once for the CPU loops and
// the CUDA kernels.
#pragma once

#include "fgn/config.hpp"

namespace fgn {

// MPS weight w(r, re) = re/r − 1 for 0 < r < re, else 0 (DESIGN.md §3). Self pairs (r = 0) and pairs
// at or beyond the radius contribute nothing.
FGN_HD inline float mps_weight(float r, float re) { return (r > 0.f && r < re) ? re / r - 1.f : 0.f; }

}  // namespace fgn
