// What build this is: recorded in output files and benchmark reports.
#pragma once

#include <string>

namespace fgn {

const char* git_commit();  // short commit hash of the source, or "unknown"
const char* build_type();  // CMake build type (Release, Debug, ...)
// Whether the build type is an optimised one (Release, RelWithDebInfo): only those give benchmarks.
bool optimised_build();
// The source tree this binary was built from: where the shipped scenes, models and validation data
// are looked up when a path is not given.
const char* source_dir();
// The current time as ISO-8601 UTC ("2026-12-14T05:20:39Z"), for the 'created' attribute of files.
std::string utc_timestamp();

}  // namespace fgn
