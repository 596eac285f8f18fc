// Text files the commands write line by line (CSV logs); whole reports go through write_file_atomically
// (atomic_file.hpp).
#pragma once

#include <cstdio>
#include <memory>
#include <string>

#include "fgn/error.hpp"

namespace fgn::cli {

struct FileCloser {
  void operator()(std::FILE* f) const {
    if (f) std::fclose(f);
  }
};
using OutputFile = std::unique_ptr<std::FILE, FileCloser>;

// Opens `path` for writing; fgn::Error naming the file (described as `what`) when that fails.
inline OutputFile open_output(const std::string& path, const char* what) {
  OutputFile f(std::fopen(path.c_str(), "w"));
  FGN_EXPECTS(f != nullptr, "cannot write ", what, " ", path);
  return f;
}

}  // namespace fgn::cli
