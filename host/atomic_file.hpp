// Whole files written through a temporary name renamed into place, so a file is whole or absent
// (reports, exports, benchmark JSON). Private to host/ and the bench/ programs.
#pragma once

#include <filesystem>
#include <fstream>
#include <string>

#include "fgn/error.hpp"

namespace fgn {

inline void write_file_atomically(const std::filesystem::path& path, const std::string& bytes) {
  const std::filesystem::path tmp = path.string() + ".tmp";
  {
    std::ofstream f(tmp, std::ios::binary);
    FGN_EXPECTS(static_cast<bool>(f), "cannot write ", tmp.string());
    f.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    f.flush();
    FGN_EXPECTS(static_cast<bool>(f), "cannot write ", tmp.string(), " (disk full?)");
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  FGN_EXPECTS(!ec, "cannot rename ", tmp.string(), " to ", path.string(), " (", ec.message(), ")");
}

}  // namespace fgn
