#include "fgn/build_info.hpp"

namespace fgn {

const char* git_commit() { return FGN_GIT_COMMIT; }
const char* build_type() { return FGN_BUILD_TYPE; }
const char* source_dir() { return FGN_SOURCE_DIR; }

}  // namespace fgn
