// Trajectory files: the fluid particles of a run, frame by frame, in one HDF5 file, plus an XDMF
// sidecar so ParaView opens the run directly. The boundary (wall and dummy particles) is stored
// once, and for a scene with moving boundaries also its positions with every frame. The layout is documented in docs/trajectory_format.md.
//
// Kill safety: a run killed at any moment (SIGKILL included) leaves a file from which every frame
// whose write_frame() had returned reads back exactly. The writer uses HDF5 SWMR (single writer,
// multiple readers) ordering and appends each frame in its own short open-write-close session, so
// between frames the file is closed and consistent for any HDF5 reader. See the format document.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "fgn/particles.hpp"
#include "fgn/span.hpp"
#include "fgn/vec3.hpp"

namespace fgn {

// Value of the root attribute format_version written (and the only one read) by this build.
inline constexpr std::int64_t trajectory_format_version = 1;

// Run description stored as root attributes.
struct TrajectoryMetadata {
  std::string scene;       // scene name (or file)
  std::string solver;      // "mps", "fgn", ...
  std::string backend;     // "cpu", "cuda"
  std::string git_commit;  // commit of the code that ran
  double l0 = 0;           // particle spacing, m
  double dt = 0;           // time step, s
  double density = 0;      // rest density, kg/m³
  double viscosity = 0;    // kinematic viscosity, m²/s
  Vec3 gravity{};          // m/s² (stored as float64)
  // ISO-8601 UTC time the file was created ("2025-01-31T12:00:00Z"). Set by the writer (a value
  // passed in is ignored); filled in by the reader.
  std::string created;
};

// One frame: the fluid particles at one step. All arrays have the frame's particle count.
struct TrajectoryFrame {
  std::int64_t step = 0;
  double time = 0;                          // s
  std::vector<Vec3> position;               // m
  std::vector<Vec3> velocity;               // m/s
  std::vector<float> pressure;              // Pa
  std::vector<float> number_density;        // MPS number density (dimensionless)
  std::vector<std::uint32_t> id;            // persistent particle id
  // Moving boundaries only: every boundary particle's position at this frame (stored order); empty
  // for a static boundary.
  std::vector<Vec3> boundary_position;      // m
  std::size_t size() const { return position.size(); }
};

struct TrajectoryWriterOptions {
  // Replace an existing file (and its sidecar) instead of refusing to.
  bool overwrite = false;
  // Shuffle + deflate the particle arrays. Each frame then starts on a chunk boundary, so a chunk is
  // never rewritten once written: the kill safety holds as for uncompressed files.
  bool compress = false;
  // Particles per chunk of the /fluid arrays (>= 1). Uncompressed, a frame smaller than a chunk
  // shares it with the next frames; compressed, each frame occupies whole chunks.
  int chunk_particles = 65536;
  // Keep the XDMF sidecar up to date (rewritten after every frame: about 2.3 KB of XML per frame
  // written so far). Off, no sidecar is written; TrajectoryReader::write_xdmf() makes one later.
  bool xdmf = true;
  // Store the boundary's positions with every frame (a scene with moving boundaries): write_frame()
  // then takes them, the boundary passed to the constructor being the positions at t = 0.
  bool moving_boundary = false;
};

// Path of the XDMF sidecar of a trajectory: the path with its extension replaced by ".xdmf".
std::string trajectory_xdmf_path(const std::string& path);

// Writes a trajectory. The file, its datasets and attributes and the boundary are created by the
// constructor; each write_frame() appends one frame and returns once it is in the file and the
// sidecar lists it. Move-only; not thread-safe (HDF5 is not). Errors throw fgn::Error naming the file.
class TrajectoryWriter {
 public:
  // `boundary`: its wall and dummy particles are stored (in their order, without velocities); its
  // fluid particles are ignored. Refuses an existing path unless options.overwrite. The path must not
  // end in ".xdmf" (that is the sidecar's name).
  TrajectoryWriter(const std::string& path, const TrajectoryMetadata& metadata, const HostParticles& boundary,
                   const TrajectoryWriterOptions& options = {});
  // Continues an existing trajectory (one this class wrote: finished, or left by a killed run) for a
  // run resumed from a checkpoint at step `keep_through`: the frames after that step are dropped
  // from the frame table (the frames that follow overwrite their rows) and write_frame() appends
  // after the last frame kept. Compression and chunk size are the file's; of `options` only xdmf
  // counts (the sidecar is rewritten for the frames kept). A file whose writer was killed inside a
  // frame write is continued as well: HDF5's "open for writing" flags are cleared (as h5clear -s
  // does), and a file HDF5 will not open for writing at all is rebuilt from the frames it holds.
  static TrajectoryWriter reopen(const std::string& path, std::int64_t keep_through,
                                 const TrajectoryWriterOptions& options = {});
  ~TrajectoryWriter();
  TrajectoryWriter(TrajectoryWriter&&) noexcept;
  TrajectoryWriter& operator=(TrajectoryWriter&&) noexcept;
  TrajectoryWriter(const TrajectoryWriter&) = delete;
  TrajectoryWriter& operator=(const TrajectoryWriter&) = delete;

  // Appends a frame of N = position.size() fluid particles (N may differ between frames and may be
  // 0); all spans must have N elements, in host memory. `step` must increase from frame to frame and
  // `time` must be finite. `boundary_position`: every boundary particle's position when the file
  // stores a moving boundary, else empty. After a failure the writer accepts no further frames.
  void write_frame(std::int64_t step, double time, Span<const Vec3> position, Span<const Vec3> velocity,
                   Span<const float> pressure, Span<const float> number_density, Span<const std::uint32_t> id,
                   Span<const Vec3> boundary_position = {});
  void write_frame(const TrajectoryFrame& frame);

  std::size_t frames_written() const;
  const std::string& path() const;

  // Ends the trajectory; further write_frame() calls throw. The file is already complete after every
  // frame, so this only releases the writer (idempotent). The destructor does the same.
  void close();

 private:
  TrajectoryWriter() = default;
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Position of one frame in the file, without its particle data.
struct TrajectoryFrameInfo {
  std::int64_t step = 0;
  double time = 0;
  std::size_t count = 0;   // particles in the frame
  std::uint64_t offset = 0;  // its first row in the /fluid arrays
};

// Reads a trajectory: a finished one, one whose writer was killed (every frame it finished is
// there), or one still being written (the frames finished when the reader was opened). Opening
// checks the format, version, datasets, dtypes, shapes and the frame table; every problem throws
// fgn::Error naming the file and what is wrong. Move-only.
class TrajectoryReader {
 public:
  explicit TrajectoryReader(const std::string& path);
  ~TrajectoryReader();
  TrajectoryReader(TrajectoryReader&&) noexcept;
  TrajectoryReader& operator=(TrajectoryReader&&) noexcept;
  TrajectoryReader(const TrajectoryReader&) = delete;
  TrajectoryReader& operator=(const TrajectoryReader&) = delete;

  const TrajectoryMetadata& metadata() const;
  std::size_t num_frames() const;
  TrajectoryFrameInfo frame_info(std::size_t k) const;
  // Frame k (0-based); fgn::Error when k >= num_frames() or the data cannot be read.
  TrajectoryFrame read_frame(std::size_t k) const;
  // The stored wall and dummy particles, in their stored order, with zero velocities (at t = 0 when
  // the boundary moves).
  HostParticles boundary() const;
  // Whether the file stores the boundary with every frame (a run with moving boundaries).
  bool moving_boundary() const;
  // The boundary at frame k: boundary() with the frame's positions when it moves.
  HostParticles boundary_at(std::size_t k) const;
  const std::string& path() const;
  // (Re)writes the XDMF sidecar at trajectory_xdmf_path(path()) for the frames this reader sees,
  // the same text the writer makes: after renaming a trajectory (the sidecar refers to the file by
  // name), for one written with the xdmf option off, or one whose writer died before updating it.
  void write_xdmf() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fgn
