// The communicator of a build without MPI: one rank (include/fgn/distributed.hpp).
#include "fgn/distributed.hpp"
#include <cstdlib>

#include "fgn/error.hpp"

namespace fgn::dist {

bool mpi_available() { return false; }
Communicator Communicator::world() { return Communicator(0, 1); }
double Communicator::sum(double v) const { return v; }
std::uint64_t Communicator::sum(std::uint64_t v) const { return v; }
std::vector<std::uint64_t> Communicator::sum(const std::vector<std::uint64_t>& v) const { return v; }
double Communicator::max(double v) const { return v; }
std::vector<std::vector<std::uint8_t>> Communicator::exchange(const std::vector<std::vector<std::uint8_t>>& send) const {
  FGN_EXPECTS(send.size() == 1, "distributed: exchange needs one buffer per rank (1), got ", send.size());
  return send;
}
void Communicator::barrier() const {}
void Communicator::abort(int code) const { std::exit(code); }
Environment::Environment(int&, char**&) {}
Environment::~Environment() = default;

}  // namespace fgn::dist
