// libFuzzer target: the reader of reference particle files (.npz: zip archive of .npy arrays).
#include <string>

#include "fgn/scene.hpp"
#include "fuzz_target.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string path = fgn::fuzz::write_input(data, size, ".npz");
  return fgn::fuzz::run_one([&] { (void)fgn::load_npz_particles(path); });
}
