#include <iostream>

#include "cli/commands.hpp"
#include "fgn/backend.hpp"

namespace fgn::cli {

void add_devices_command(CLI::App& app) {
  auto* cmd = app.add_subcommand("devices", "List the compute backends of this build and the devices they see");
  cmd->callback([] {
    std::cout << "cpu:  " << device_description(Backend::cpu) << "\n";
    if (!cuda_compiled()) {
      std::cout << "cuda: not in this build\n";
    } else if (!cuda_device_available()) {
      std::cout << "cuda: compiled in, no usable GPU\n";
    } else {
      std::cout << "cuda: " << device_description(Backend::cuda) << "\n";
    }
    std::cout << "auto: " << to_string(resolve_backend("auto")) << "\n";
  });
}

}  // namespace fgn::cli
