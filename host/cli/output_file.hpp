// Text files the commands write (CSV logs, Markdown summaries, reports).
#pragma once

#include <cstdio>
#include <filesystem>
#include <fstream>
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

// Writes `text` to `path` through a temporary file renamed into place, so a report is whole or absent.
inline void write_text_atomically(const std::filesystem::path& path, const std::string& text) {
  const std::filesystem::path tmp = path.string() + ".tmp";
  {
    std::ofstream f(tmp, std::ios::binary);
    FGN_EXPECTS(static_cast<bool>(f), "cannot write ", tmp.string());
    f << text;
    f.flush();
    FGN_EXPECTS(static_cast<bool>(f), "cannot write ", tmp.string(), " (disk full?)");
  }
  std::filesystem::rename(tmp, path);
}

}  // namespace fgn::cli
