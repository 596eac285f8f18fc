// fgn: the command-line tool. One subcommand per job.
#include <CLI/CLI.hpp>

#include <exception>
#include <iostream>

#include "fgn/backend.hpp"
#include "fgn/config.hpp"
#include "fgn/error.hpp"

int main(int argc, char** argv) {
  CLI::App app{"fgn — Fluid Graph Networks: learned (FGN) and classical (MPS) particle fluid simulation"};
  app.set_version_flag("--version", fgn::version_string);
  app.require_subcommand(1);

  auto* devices = app.add_subcommand("devices", "List the compute backends of this build and the devices they see");
  devices->callback([] {
    std::cout << "cpu:  " << fgn::device_description(fgn::Backend::cpu) << "\n";
    if (!fgn::cuda_compiled()) {
      std::cout << "cuda: not in this build\n";
    } else if (!fgn::cuda_device_available()) {
      std::cout << "cuda: compiled in, no usable GPU\n";
    } else {
      std::cout << "cuda: " << fgn::device_description(fgn::Backend::cuda) << "\n";
    }
    std::cout << "auto: " << fgn::to_string(fgn::resolve_backend("auto")) << "\n";
  });

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  } catch (const fgn::Error& e) {
    std::cerr << "fgn: error: " << e.what() << "\n";
    return 2;
  } catch (const fgn::DeviceError& e) {
    std::cerr << "fgn: device error: " << e.what() << "\n";
    return 3;
  } catch (const std::exception& e) {
    std::cerr << "fgn: error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
