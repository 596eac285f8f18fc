#include "fgn/build_info.hpp"

#include <ctime>
#include <string>

#include "fgn_git_commit.h"  // generated at build time (cmake/git_commit.cmake)

namespace fgn {

const char* git_commit() { return FGN_GIT_COMMIT; }
const char* build_type() { return FGN_BUILD_TYPE; }
bool optimised_build() {
  const std::string t = FGN_BUILD_TYPE;
  return t == "Release" || t == "RelWithDebInfo";
}
const char* source_dir() { return FGN_SOURCE_DIR; }

std::string utc_timestamp() {
  const std::time_t t = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

}  // namespace fgn
