// Helper process of the trajectory tests (tests/test_trajectory.cpp).
//
//   write <file> <frames> [--compress] [--chunk N] [--sleep-ms M] [--hang-after K]
//       Writes fixture frames 0, 1, ... (tools/trajectory_fixture.hpp), printing "frame <k>" once
//       write_frame(k) has returned; frames = 0 writes until killed. --sleep-ms pauses after each
//       frame, --hang-after waits for the kill after frame K (a run killed between frames).
//   set-attr-int64 <file> <name> <value>      Replaces a root attribute with an int64.
//   set-attr-string <file> <name> <value>     Replaces a root attribute with a string.
//   replace-dataset <file> <path> <dtype> <rows> [<columns>]
//       Replaces a dataset by a zero-filled one (dtype float32, float64, uint8, uint32 or int64).
//   set-int64 <file> <path> <index> <value>   Overwrites one element of a 1-D int64 dataset.
//   delete <file> <path>                      Removes a link (group or dataset).
//   delete-attr <file> <name>                 Removes a root attribute.
//
// The edit commands make the malformed files the reader must reject; they live here because the
// test binary is built without HDF5.
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <string>
#include <thread>
#include <vector>

#include "fgn/error.hpp"
#include "fgn/trajectory.hpp"
#include "hdf5_util.hpp"
#include "tools/trajectory_fixture.hpp"

namespace {

using namespace fgn;

int usage() {
  std::fprintf(stderr,
               "usage: fgn_test_trajectory_writer write <file> <frames> [--compress] [--chunk N] [--sleep-ms M]\n"
               "                                  [--hang-after K]\n"
               "       fgn_test_trajectory_writer set-attr-int64|set-attr-string <file> <name> <value>\n"
               "       fgn_test_trajectory_writer replace-dataset <file> <path> <dtype> <rows> [<columns>]\n"
               "       fgn_test_trajectory_writer set-int64 <file> <path> <index> <value>\n"
               "       fgn_test_trajectory_writer delete <file> <path>\n"
               "       fgn_test_trajectory_writer delete-attr <file> <name>\n");
  return 2;
}

int run_write(const std::vector<std::string>& args) {
  if (args.size() < 2) return usage();
  TrajectoryWriterOptions opt;
  int sleep_ms = 0;
  long hang_after = -1;
  for (std::size_t i = 2; i < args.size(); ++i) {
    if (args[i] == "--compress") opt.compress = true;
    else if (args[i] == "--chunk" && i + 1 < args.size()) opt.chunk_particles = std::stoi(args[++i]);
    else if (args[i] == "--sleep-ms" && i + 1 < args.size()) sleep_ms = std::stoi(args[++i]);
    else if (args[i] == "--hang-after" && i + 1 < args.size()) hang_after = std::stol(args[++i]);
    else return usage();
  }
  const long frames = std::stol(args[1]);
  TrajectoryWriter writer(args[0], test::fixture_metadata(), test::fixture_boundary(), opt);
  for (long k = 0; frames == 0 || k < frames; ++k) {
    writer.write_frame(test::fixture_frame(static_cast<std::size_t>(k)));
    std::printf("frame %ld\n", k);
    std::fflush(stdout);
    if (sleep_ms > 0) std::this_thread::sleep_for(std::chrono::milliseconds(sleep_ms));
    while (k == hang_after) std::this_thread::sleep_for(std::chrono::seconds(1));
  }
  writer.close();
  return 0;
}

h5::File open_rw(const std::string& path) {
  h5::PropList fapl = h5::file_access({true, false, 0});
  return h5::open_file(path, H5F_ACC_RDWR, fapl);
}

template <class T>
void replace_with(hid_t file, const std::string& path, hsize_t rows, hsize_t columns) {
  std::vector<T> zeros(rows * (columns ? columns : 1));
  h5::write_dataset<T>(file, path, zeros.data(), rows, columns, {});
}

int run_edit(const std::string& cmd, const std::vector<std::string>& a) {
  if (a.size() < 2) return usage();
  h5::File file = open_rw(a[0]);
  if (cmd == "set-attr-int64" && a.size() == 3) {
    h5::write_attribute_int64(file, a[1], std::stoll(a[2]));
  } else if (cmd == "set-attr-string" && a.size() == 3) {
    h5::write_attribute_string(file, a[1], a[2]);
  } else if (cmd == "replace-dataset" && (a.size() == 4 || a.size() == 5)) {
    h5::check(H5Ldelete(file, a[1].c_str(), H5P_DEFAULT), file, a[1], "cannot delete");
    const hsize_t rows = std::stoull(a[3]), columns = a.size() == 5 ? std::stoull(a[4]) : 0;
    const std::string& t = a[2];
    if (t == "float32") replace_with<float>(file, a[1], rows, columns);
    else if (t == "float64") replace_with<double>(file, a[1], rows, columns);
    else if (t == "uint8") replace_with<std::uint8_t>(file, a[1], rows, columns);
    else if (t == "uint32") replace_with<std::uint32_t>(file, a[1], rows, columns);
    else if (t == "int64") replace_with<std::int64_t>(file, a[1], rows, columns);
    else return usage();
  } else if (cmd == "set-int64" && a.size() == 4) {
    h5::Dataset ds = h5::open_dataset(file, a[1]);
    const std::int64_t v = std::stoll(a[3]);
    h5::write_rows<std::int64_t>(ds, std::stoull(a[2]), &v, 1);
  } else if (cmd == "delete" && a.size() == 2) {
    h5::check(H5Ldelete(file, a[1].c_str(), H5P_DEFAULT), file, a[1], "cannot delete");
  } else if (cmd == "delete-attr" && a.size() == 2) {
    h5::check(H5Adelete(file, a[1].c_str()), file, "", "cannot delete attribute " + a[1]);
  } else {
    return usage();
  }
  h5::check(file.close(), a[0], "cannot close");
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) return usage();
  const std::string cmd = argv[1];
  const std::vector<std::string> args(argv + 2, argv + argc);
  try {
    if (cmd == "write") return run_write(args);
    return run_edit(cmd, args);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
}
