// Exports of trajectories for other tools: PLY point clouds of frames (Blender, Houdini, ParaView)
// and gauge time series (free-surface height at a point, pressure at a probe, front position) as
// CSV. The HDF5 + XDMF trajectory itself opens in ParaView (docs/trajectory_format.md).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "fgn/particles.hpp"
#include "fgn/trajectory.hpp"
#include "fgn/vec3.hpp"

namespace fgn {

// Writes one frame's fluid particles as a binary little-endian PLY file: float x y z, vx vy vz,
// pressure, number_density and uint id per vertex. Written to a temporary name and renamed into
// place, so the file is whole or absent.
void write_ply_frame(const std::string& path, const TrajectoryFrame& frame);
// The boundary particles (walls and dummies) of a run: float x y z and uchar kind (2 wall, 3 dummy,
// the numbering of reference scenes).
void write_ply_boundary(const std::string& path, const HostParticles& boundary);

// A measuring point read from the fluid particles of each frame.
//   height:X,Y      top edge (z + l0/2) of the highest fluid particle within l0 of the vertical line
//                   through (X, Y); NaN when no fluid is there
//   pressure:X,Y,Z  the MPS-weighted mean (w = re/r − 1, re = 2.1 l0) of the fluid pressure around the
//                   probe; NaN when no fluid particle is within re
//   front:+x        leading edge (centre ± l0/2) of the fluid along an axis (+x, -x, +y, -y, +z, -z)
// Height and front leave out droplets: particles with fewer than two fluid neighbours within 2.1 l0.
struct Gauge {
  enum class Kind { height, pressure, front } kind = Kind::height;
  std::string name;  // the specification as given: the CSV column's name
  Vec3 at{};         // height: (X, Y, ·); pressure: (X, Y, Z)
  int axis = 0;      // front: 0 x, 1 y, 2 z
  float sign = 1;    // front: +1 or −1
};

// Parses a gauge specification (above); fgn::Error naming it when malformed.
Gauge parse_gauge(const std::string& spec);

// The value of each gauge at one frame of a run with particle spacing l0.
std::vector<double> gauge_values(const std::vector<Gauge>& gauges, const TrajectoryFrame& frame, double l0);

// Number of other points within `radius` of each point (the droplet test of the gauges and of the
// dam-break analysis).
std::vector<std::uint32_t> neighbour_counts(const std::vector<Vec3>& x, float radius);

}  // namespace fgn
