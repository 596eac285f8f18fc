// Subcommands of the fgn tool; each file host/cli/cmd_<name>.cpp adds one.
#pragma once

#include <CLI/CLI.hpp>

namespace fgn::cli {

void add_devices_command(CLI::App& app);
void add_scene_command(CLI::App& app);
void add_simulate_command(CLI::App& app);
void add_generate_command(CLI::App& app);
void add_validate_command(CLI::App& app);
void add_render_command(CLI::App& app);
void add_export_command(CLI::App& app);
void add_train_command(CLI::App& app);
void add_eval_command(CLI::App& app);
void add_bench_command(CLI::App& app);
void add_stress_command(CLI::App& app);

}  // namespace fgn::cli
