// libFuzzer target: the OBJ, STL and PLY readers and the closedness check. The first byte picks the
// format, the rest is the file.
#include <string>

#include "fgn/mesh.hpp"
#include "fuzz_target.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  static const char* const ext[] = {".obj", ".stl", ".ply"};
  const std::string path = fgn::fuzz::write_input(data + 1, size - 1, ext[data[0] % 3]);
  return fgn::fuzz::run_one([&] {
    const fgn::TriangleMesh m = fgn::load_mesh(path);
    fgn::check_closed_mesh(m, path);
    // A closed mesh also answers the queries the scene builder asks.
    const fgn::MeshVolume v(m, 0.1);
    (void)v.contains({0.1, 0.2, 0.3});
    (void)v.distance({0.1, 0.2, 0.3});
  });
}
