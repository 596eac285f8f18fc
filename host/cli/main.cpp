// fgn: the command-line tool. One subcommand per job (see host/cli/commands.hpp).
#include <CLI/CLI.hpp>

#include <exception>
#include <iostream>

#include "cli/commands.hpp"
#include "fgn/config.hpp"
#include "fgn/error.hpp"

int main(int argc, char** argv) {
  CLI::App app{"fgn — Fluid Graph Networks: learned (FGN) and classical (MPS) particle fluid simulation"};
  app.set_version_flag("--version", fgn::version_string);
  app.require_subcommand(1);
  fgn::cli::add_devices_command(app);
  fgn::cli::add_scene_command(app);
  fgn::cli::add_simulate_command(app);
  fgn::cli::add_generate_command(app);
  fgn::cli::add_validate_command(app);
  fgn::cli::add_render_command(app);
  fgn::cli::add_export_command(app);
  fgn::cli::add_train_command(app);
  fgn::cli::add_eval_command(app);
  fgn::cli::add_bench_command(app);
  fgn::cli::add_stress_command(app);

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
