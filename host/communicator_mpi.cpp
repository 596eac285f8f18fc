// The communicator over MPI (include/fgn/distributed.hpp): the only file that includes mpi.h.
#include <mpi.h>

#include <cstdlib>
#include <limits>

#include "fgn/distributed.hpp"
#include "fgn/error.hpp"

namespace fgn::dist {
namespace {

void check(int rc, const char* what) {
  if (rc == MPI_SUCCESS) return;
  char text[MPI_MAX_ERROR_STRING];
  int len = 0;
  MPI_Error_string(rc, text, &len);
  throw Error(std::string("MPI: ") + what + " failed: " + std::string(text, static_cast<std::size_t>(len)));
}

bool initialised() {
  int flag = 0;
  MPI_Initialized(&flag);
  return flag != 0;
}

}  // namespace

bool mpi_available() { return true; }

Communicator Communicator::world() {
  if (!initialised()) return Communicator(0, 1);
  int rank = 0, size = 1;
  check(MPI_Comm_rank(MPI_COMM_WORLD, &rank), "MPI_Comm_rank");
  check(MPI_Comm_size(MPI_COMM_WORLD, &size), "MPI_Comm_size");
  return Communicator(rank, size);
}

double Communicator::sum(double v) const {
  if (size_ == 1) return v;
  double out = 0;
  check(MPI_Allreduce(&v, &out, 1, MPI_DOUBLE, MPI_SUM, MPI_COMM_WORLD), "MPI_Allreduce");
  return out;
}

std::uint64_t Communicator::sum(std::uint64_t v) const {
  if (size_ == 1) return v;
  std::uint64_t out = 0;
  check(MPI_Allreduce(&v, &out, 1, MPI_UINT64_T, MPI_SUM, MPI_COMM_WORLD), "MPI_Allreduce");
  return out;
}

std::vector<std::uint64_t> Communicator::sum(const std::vector<std::uint64_t>& v) const {
  if (size_ == 1) return v;
  FGN_EXPECTS(v.size() <= static_cast<std::size_t>(std::numeric_limits<int>::max()), "MPI: vector too long");
  std::vector<std::uint64_t> out(v.size());
  check(MPI_Allreduce(v.data(), out.data(), static_cast<int>(v.size()), MPI_UINT64_T, MPI_SUM, MPI_COMM_WORLD),
        "MPI_Allreduce");
  return out;
}

double Communicator::max(double v) const {
  if (size_ == 1) return v;
  double out = 0;
  check(MPI_Allreduce(&v, &out, 1, MPI_DOUBLE, MPI_MAX, MPI_COMM_WORLD), "MPI_Allreduce");
  return out;
}

std::vector<std::vector<std::uint8_t>> Communicator::exchange(const std::vector<std::vector<std::uint8_t>>& send) const {
  FGN_EXPECTS(send.size() == static_cast<std::size_t>(size_), "distributed: exchange needs one buffer per rank (",
              size_, "), got ", send.size());
  if (size_ == 1) return send;
  // Sizes first (an all-to-all of counts), then the bytes (all-to-all-v). Counts are in bytes and must
  // fit an int per message; larger exchanges would need MPI_Alltoallv_c (MPI 4).
  std::vector<int> send_counts(send.size()), recv_counts(send.size()), send_displs(send.size()), recv_displs(send.size());
  std::size_t send_total = 0;
  for (std::size_t r = 0; r < send.size(); ++r) {
    FGN_EXPECTS(send[r].size() <= static_cast<std::size_t>(std::numeric_limits<int>::max()), "MPI: a message of ",
                send[r].size(), " bytes is too large");
    send_counts[r] = static_cast<int>(send[r].size());
    send_displs[r] = static_cast<int>(send_total);
    send_total += send[r].size();
  }
  FGN_EXPECTS(send_total <= static_cast<std::size_t>(std::numeric_limits<int>::max()), "MPI: exchange too large");
  check(MPI_Alltoall(send_counts.data(), 1, MPI_INT, recv_counts.data(), 1, MPI_INT, MPI_COMM_WORLD), "MPI_Alltoall");
  std::size_t recv_total = 0;
  for (std::size_t r = 0; r < send.size(); ++r) {
    recv_displs[r] = static_cast<int>(recv_total);
    recv_total += static_cast<std::size_t>(recv_counts[r]);
  }
  FGN_EXPECTS(recv_total <= static_cast<std::size_t>(std::numeric_limits<int>::max()), "MPI: exchange too large");
  std::vector<std::uint8_t> out_bytes(send_total), in_bytes(recv_total);
  for (std::size_t r = 0; r < send.size(); ++r)
    std::copy(send[r].begin(), send[r].end(), out_bytes.begin() + send_displs[r]);
  check(MPI_Alltoallv(out_bytes.data(), send_counts.data(), send_displs.data(), MPI_BYTE, in_bytes.data(),
                      recv_counts.data(), recv_displs.data(), MPI_BYTE, MPI_COMM_WORLD),
        "MPI_Alltoallv");
  std::vector<std::vector<std::uint8_t>> received(send.size());
  for (std::size_t r = 0; r < send.size(); ++r)
    received[r].assign(in_bytes.begin() + recv_displs[r], in_bytes.begin() + recv_displs[r] + recv_counts[r]);
  return received;
}

void Communicator::barrier() const {
  if (size_ > 1) check(MPI_Barrier(MPI_COMM_WORLD), "MPI_Barrier");
}

void Communicator::abort(int code) const {
  if (initialised()) MPI_Abort(MPI_COMM_WORLD, code);
  std::exit(code);
}

Environment::Environment(int& argc, char**& argv) {
  if (initialised()) return;
  if (!std::getenv("OMPI_COMM_WORLD_SIZE") && !std::getenv("PMI_SIZE") && !std::getenv("PMIX_RANK")) return;
  int provided = 0;
  check(MPI_Init_thread(&argc, &argv, MPI_THREAD_FUNNELED, &provided), "MPI_Init_thread");
}

Environment::~Environment() {
  int finalized = 0;
  MPI_Finalized(&finalized);
  if (initialised() && !finalized) MPI_Finalize();
}

}  // namespace fgn::dist
