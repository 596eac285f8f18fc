// Training datasets: the intermediate states of MPS steps (DESIGN.md §3) that supervise the three
// networks, one HDF5 file holding several scenes. The layout is documented in docs/dataset_format.md.
//
// A frame stores, per fluid particle, the state at the start of the step (xⁿ, vⁿ), the advection
// label a_adv, the collision label Δv, and the number density n* and pressure p after the collision
// (p: the pressure equation's solution before the clamp at 0); per pressure-carrying wall particle
// (n* ≥ β n0), n* and p. The other intermediate states follow
// exactly from these by the solver's own update formulas:
//   v* = vⁿ + dt a_adv,  x* = xⁿ + dt v*,  v** = v* + Δv,  x** = x* + dt Δv.
// Wall and dummy particles do not move: they are stored once per scene.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "fgn/mps_constants.hpp"
#include "fgn/particles.hpp"
#include "fgn/scene.hpp"
#include "fgn/vec3.hpp"

namespace fgn {

inline constexpr std::int64_t dataset_format_version = 2;

struct DatasetSceneInfo {
  std::string name;
  std::string source;   // scene file
  std::string split;    // "train", "test", "generalization", ...
  PhysicalParameters physics;
  MpsSettings mps;
  LatticeConstants lattice;
  std::string stopped;  // empty, or why the run stopped before its last step
};

// A scene's description for the dataset (name and source from the scene), and back: a Scene with
// the physics and MPS settings of a dataset scene (no particles; what the solvers' coefficients need).
DatasetSceneInfo dataset_scene_info(const Scene& scene, const LatticeConstants& lattice, const std::string& split);
Scene scene_of(const DatasetSceneInfo& info);

struct LabelFrame {
  std::int64_t step = 0;  // the step these labels belong to (xⁿ is the state after `step` steps)
  std::vector<std::uint32_t> id;
  std::vector<Vec3> x, v, a_adv, dv;  // xⁿ, vⁿ, a_adv, Δv per fluid particle
  std::vector<float> n_star, p;       // n*, p per fluid particle
  std::vector<std::uint32_t> wall_index;  // index into the scene's boundary arrays
  std::vector<float> wall_n_star, wall_p;
  std::size_t fluid() const { return id.size(); }
};

// The derived intermediate states of a frame (see above).
struct IntermediateStates {
  std::vector<Vec3> x_star, v_star, x_2star, v_2star;
};
IntermediateStates intermediate_states(const LabelFrame& f, float dt);

class DatasetWriter {
 public:
  DatasetWriter(const std::string& path, bool overwrite);
  ~DatasetWriter();
  DatasetWriter(DatasetWriter&&) noexcept;
  DatasetWriter& operator=(DatasetWriter&&) noexcept;

  // Starts a scene; `particles`: its wall and dummy particles are stored (fluid ignored).
  void begin_scene(const DatasetSceneInfo& info, const HostParticles& particles);
  void write_frame(const LabelFrame& frame);
  // Finishes the scene (`stopped`: why the run ended early, or empty).
  void end_scene(const std::string& stopped = {});
  void close();
  std::size_t scenes_written() const;
  std::size_t frames_in_scene() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

class DatasetReader {
 public:
  explicit DatasetReader(const std::string& path);
  ~DatasetReader();
  DatasetReader(DatasetReader&&) noexcept;
  DatasetReader& operator=(DatasetReader&&) noexcept;

  std::size_t num_scenes() const;
  const DatasetSceneInfo& scene(std::size_t k) const;
  std::size_t num_frames(std::size_t k) const;
  // Wall and dummy particles of scene k, in stored order (dummy first).
  const HostParticles& boundary(std::size_t k) const;
  LabelFrame read_frame(std::size_t k, std::size_t f) const;
  const std::string& path() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fgn
