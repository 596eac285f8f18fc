// LD_PRELOAD shim for the trajectory kill tests: simulates a SIGKILL that lands inside a write.
//
// Linux copies a write() into the page cache one page at a time and stops between pages when the
// process has been killed, so a kill can leave a write that spans a page boundary half done. With
//   FGN_TEAR_AT=N   the process's N-th pwrite() writes only its bytes up to the first 4096-byte
//                   page boundary (nothing when it does not cross one) and the process then
//                   SIGKILLs itself;
//   FGN_TEAR_LOG=F  every pwrite() is logged to file F as "<index> <offset> <bytes>".
// HDF5's default (sec2) driver writes with pwrite(), so this reaches every write HDF5 makes.
#include <dlfcn.h>
#include <signal.h>
#include <sys/types.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>

namespace {

using PwriteFn = ssize_t (*)(int, const void*, size_t, off_t);

long write_index = 0;

ssize_t torn_pwrite(int fd, const void* buf, size_t n, off_t off) {
  static const PwriteFn real = reinterpret_cast<PwriteFn>(dlsym(RTLD_NEXT, "pwrite"));
  static const long tear_at = std::getenv("FGN_TEAR_AT") ? std::atol(std::getenv("FGN_TEAR_AT")) : 0;
  static const char* log_path = std::getenv("FGN_TEAR_LOG");
  ++write_index;
  if (log_path) {
    if (std::FILE* log = std::fopen(log_path, "a")) {
      std::fprintf(log, "%ld %lld %zu\n", write_index, static_cast<long long>(off), n);
      std::fclose(log);
    }
  }
  if (write_index == tear_at) {
    const size_t to_boundary = 4096 - static_cast<size_t>(off % 4096);
    if (to_boundary < n) real(fd, buf, to_boundary, off);
    raise(SIGKILL);
  }
  return real(fd, buf, n, off);
}

}  // namespace

extern "C" ssize_t pwrite(int fd, const void* buf, size_t n, off_t off) { return torn_pwrite(fd, buf, n, off); }
extern "C" ssize_t pwrite64(int fd, const void* buf, size_t n, off_t off) { return torn_pwrite(fd, buf, n, off); }
