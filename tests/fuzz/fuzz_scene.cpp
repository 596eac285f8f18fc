// libFuzzer target: the scene parser on arbitrary text.
#include <string>

#include "fgn/scene.hpp"
#include "fuzz_target.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  return fgn::fuzz::run_one([&] { (void)fgn::parse_scene(text, "fuzz.json"); });
}
