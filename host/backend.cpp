#include "fgn/backend.hpp"

#include <omp.h>

#include <fstream>
#include <string>

#include "fgn/detail/runtime.hpp"
#include "fgn/error.hpp"

namespace fgn {

const char* to_string(Backend b) { return b == Backend::cuda ? "cuda" : "cpu"; }

bool cuda_compiled() {
#if defined(FGN_HAVE_CUDA)
  return true;
#else
  return false;
#endif
}

bool cuda_device_available() { return cuda_compiled() && detail::cuda::device_available(); }

Backend resolve_backend(std::string_view name) {
  if (name == "cpu") return Backend::cpu;
  if (name == "auto") return cuda_device_available() ? Backend::cuda : Backend::cpu;
  if (name == "cuda") {
    if (!cuda_compiled())
      throw Error("backend 'cuda' requested, but this build has no CUDA backend (configure with FGN_ENABLE_CUDA=ON)");
    if (!detail::cuda::device_available())
      throw Error("backend 'cuda' requested, but no usable CUDA GPU was found (no device, or no driver); use --backend cpu or auto");
    return Backend::cuda;
  }
  throw Error(detail::concat("unknown backend '", name, "' (expected auto, cpu or cuda)"));
}

namespace {
std::string cpu_model() {
  std::ifstream in("/proc/cpuinfo");
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("model name", 0) == 0) {
      const auto colon = line.find(':');
      if (colon != std::string::npos) return line.substr(line.find_first_not_of(" \t", colon + 1));
    }
  }
  return "unknown CPU";
}
}  // namespace

std::string device_description(Backend b) {
  if (b == Backend::cuda) return detail::cuda::device_description();
  return detail::concat(cpu_model(), ", ", omp_get_max_threads(), " threads");
}

}  // namespace fgn
