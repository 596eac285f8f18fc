// fgn: the command-line tool. One subcommand per job (see host/cli/commands.hpp).
#include <CLI/CLI.hpp>

#include <exception>
#include <iostream>

#include "cli/commands.hpp"
#include "fgn/config.hpp"
#include "fgn/distributed.hpp"
#include "fgn/error.hpp"

namespace {

// Started by mpirun with several ranks, an error may stop some ranks only: the others would wait in
// a collective for ever, so every rank ends the whole run.
int fail(const fgn::dist::Communicator& comm, const char* what, const char* message, int code) {
  if (comm.size() == 1) {
    std::cerr << "fgn: " << what << ": " << message << "\n";
    return code;
  }
  std::cerr << "fgn: " << what << " (rank " << comm.rank() << " of " << comm.size() << "): " << message << "\n";
  std::cerr.flush();
  comm.abort(code);
}

}  // namespace

int main(int argc, char** argv) {
  fgn::dist::Environment mpi(argc, argv);
  const fgn::dist::Communicator comm = fgn::dist::Communicator::world();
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
  } catch (const CLI::RuntimeError& e) {
    return e.get_exit_code();  // a command's own status: it has printed its error
  } catch (const CLI::ParseError& e) {
    const int rc = app.exit(e);  // prints the help, or what is wrong with the command line
    return rc == 0 ? 0 : 2;      // an unknown option, a missing file or a bad value is bad input
  } catch (const fgn::Error& e) {
    return fail(comm, "error", e.what(), 2);
  } catch (const fgn::DeviceError& e) {
    return fail(comm, "device error", e.what(), 3);
  } catch (const std::exception& e) {
    return fail(comm, "error", e.what(), 1);
  }
  return 0;
}
