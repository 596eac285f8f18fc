// Checkpoints of `fgn simulate`: a solver's complete state (fgn/solver_state.hpp) with what a run
// continued from it must match (scene, solver, model, time step, ...), in one HDF5 file next to the
// trajectory (RUN.h5 -> RUN.ckpt.h5). Written atomically: a killed run leaves the previous
// checkpoint or the new one, never a partial file. The layout is documented in
// docs/checkpoint_format.md.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "fgn/solver_state.hpp"

namespace fgn {

// Value of the root attribute format_version written (and the only one read) by this build.
inline constexpr std::int64_t checkpoint_format_version = 1;

// What a continued run must match to go on exactly (compared by checkpoint_mismatches).
struct CheckpointRun {
  std::string solver;         // "mps", "fgn"
  std::string backend;        // "cpu", "cuda"
  std::string scene_file;     // as given on the command line (reported, not compared)
  std::string scene_hash;     // file_content_hash of the scene file (and of its particles_file)
  std::string model_file;     // FGN: the model file (reported, not compared); empty for MPS
  std::string model_hash;     // FGN: file_content_hash of the model file
  double dt = 0;              // s, the time step used (after command-line overrides), as float32
  double cg_tolerance = 0;    // MPS: CG tolerance used
  std::int64_t cg_max_iterations = 0;  // MPS: CG iteration cap used
  bool guard = false;         // guard mode (it changes the state it clamps)
};

struct Checkpoint {
  CheckpointRun run;
  SolverState state;
  std::string scene_text;     // the scene file's content, for reference
  // Filled in by the reader (the writer sets its own values).
  std::string git_commit, created;
};

// "run.h5" -> "run.ckpt.h5": the checkpoint file of a trajectory (its extension replaced).
std::string checkpoint_path(const std::string& trajectory);

// "fnv1a64:<16 hex digits>" of the bytes of the files, read in order; fgn::Error naming a file
// that cannot be read. Detects changed content, not tampering.
std::string file_content_hash(const std::vector<std::string>& paths);

// Writes `path` atomically: a temporary file next to it (path + ".tmp"), closed, then renamed over
// `path`. fgn::Error naming the file on failure (an older checkpoint is then left as it was).
void write_checkpoint(const std::string& path, const Checkpoint& checkpoint);

// Reads and checks a checkpoint (format, version, array shapes, the state's consistency);
// fgn::Error naming the file and the problem.
Checkpoint read_checkpoint(const std::string& path);

// Differences between a checkpoint's run and the run about to continue it, one line each ("dt is
// 0.002 s in the checkpoint, 0.001 s now"); empty when the run may continue.
std::vector<std::string> checkpoint_mismatches(const CheckpointRun& saved, const CheckpointRun& now);

}  // namespace fgn
