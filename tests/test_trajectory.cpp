// Trajectory files: exact round trips, kill safety (a helper process SIGKILLed while writing), the
// reader's errors on damaged or foreign files, and the XDMF sidecar.
#include <gtest/gtest.h>

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <random>
#include <regex>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "fgn/error.hpp"
#include "fgn/trajectory.hpp"
#include "test_util.hpp"
#include "tools/trajectory_fixture.hpp"

extern char** environ;

namespace fgn {
namespace {

namespace fs = std::filesystem;
using test::fixture_boundary;
using test::fixture_frame;
using test::fixture_metadata;
using test::frames_identical;

const char* const writer_tool = FGN_TEST_TRAJECTORY_WRITER;
const char* const tear_writes_shim = FGN_TEST_TEAR_WRITES;

// --- a child process whose stdout we read line by line ------------------------------------------

class Child {
 public:
  // `env` ("NAME=value") is added to this process's environment.
  explicit Child(const std::vector<std::string>& argv, const std::vector<std::string>& env = {}) {
    int fds[2];
    if (pipe(fds) != 0) throw std::runtime_error("pipe failed");
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_adddup2(&actions, fds[1], STDOUT_FILENO);
    posix_spawn_file_actions_addclose(&actions, fds[0]);
    posix_spawn_file_actions_addclose(&actions, fds[1]);
    std::vector<char*> args;
    for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
    args.push_back(nullptr);
    std::vector<char*> envp;
    for (char** e = environ; *e; ++e) envp.push_back(*e);
    for (const auto& e : env) envp.push_back(const_cast<char*>(e.c_str()));
    envp.push_back(nullptr);
    const int rc = posix_spawn(&pid_, argv[0].c_str(), &actions, nullptr, args.data(), envp.data());
    posix_spawn_file_actions_destroy(&actions);
    close(fds[1]);
    fd_ = fds[0];
    if (rc != 0) {
      pid_ = -1;
      throw std::runtime_error("cannot start " + argv[0]);
    }
  }
  ~Child() {
    kill_now();
    if (fd_ >= 0) close(fd_);
  }
  Child(const Child&) = delete;
  Child& operator=(const Child&) = delete;

  // Next line of output; false at end of output or when `timeout` passes first.
  bool read_line(std::string& line, std::chrono::milliseconds timeout) {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    for (;;) {
      const auto nl = buffer_.find('\n');
      if (nl != std::string::npos) {
        line = buffer_.substr(0, nl);
        buffer_.erase(0, nl + 1);
        return true;
      }
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
      pollfd p{fd_, POLLIN, 0};
      if (poll(&p, 1, static_cast<int>(std::max<long long>(0, left.count()))) <= 0) return false;
      char buf[4096];
      const ssize_t got = read(fd_, buf, sizeof buf);
      if (got <= 0) return false;
      buffer_.append(buf, static_cast<std::size_t>(got));
    }
  }
  void kill_now() {
    if (pid_ <= 0) return;
    kill(pid_, SIGKILL);
    waitpid(pid_, &status_, 0);
    pid_ = -1;
  }
  int wait() {
    if (pid_ > 0) waitpid(pid_, &status_, 0);
    pid_ = -1;
    return WIFEXITED(status_) ? WEXITSTATUS(status_) : -1;
  }

 private:
  pid_t pid_ = -1;
  int fd_ = -1;
  int status_ = 0;
  std::string buffer_;
};

int run_tool(const std::vector<std::string>& args) {
  std::vector<std::string> argv{writer_tool};
  argv.insert(argv.end(), args.begin(), args.end());
  Child c(argv);
  return c.wait();
}

// --- a minimal XML reader (well-formedness, elements, attributes, text) ------------------------------

struct XmlElement {
  std::string name;
  std::map<std::string, std::string> attrs;
  std::vector<XmlElement> children;
  std::string text;
  std::vector<const XmlElement*> all(const std::string& child_name) const {
    std::vector<const XmlElement*> out;
    for (const auto& c : children)
      if (c.name == child_name) out.push_back(&c);
    return out;
  }
  const XmlElement& one(const std::string& child_name) const {
    const auto v = all(child_name);
    if (v.size() != 1) throw std::runtime_error("<" + name + "> has " + std::to_string(v.size()) + " <" + child_name + ">");
    return *v[0];
  }
};

class XmlParser {
 public:
  explicit XmlParser(std::string s) : s_(std::move(s)) {}
  XmlElement parse() {
    skip_prolog();
    XmlElement root = element();
    skip_misc();
    if (pos_ != s_.size()) fail("content after the root element");
    return root;
  }

 private:
  [[noreturn]] void fail(const std::string& what) const {
    throw std::runtime_error("XML: " + what + " at offset " + std::to_string(pos_));
  }
  bool starts(const char* p) const { return s_.compare(pos_, std::strlen(p), p) == 0; }
  void skip_ws() {
    while (pos_ < s_.size() && std::isspace(static_cast<unsigned char>(s_[pos_]))) ++pos_;
  }
  void skip_past(const char* end) {
    const auto e = s_.find(end, pos_);
    if (e == std::string::npos) fail(std::string("missing ") + end);
    pos_ = e + std::strlen(end);
  }
  void skip_misc() {
    for (;;) {
      skip_ws();
      if (starts("<!--")) skip_past("-->");
      else if (starts("<?")) skip_past("?>");
      else return;
    }
  }
  void skip_prolog() {
    skip_misc();
    if (starts("<!DOCTYPE")) {
      const auto bracket = s_.find('[', pos_), close = s_.find('>', pos_);
      if (bracket != std::string::npos && bracket < close) {
        pos_ = bracket;
        skip_past("]");
      }
      skip_past(">");
    }
    skip_misc();
  }
  std::string name() {
    const std::size_t b = pos_;
    while (pos_ < s_.size() && (std::isalnum(static_cast<unsigned char>(s_[pos_])) || std::strchr(":_-.", s_[pos_]))) ++pos_;
    if (pos_ == b) fail("expected a name");
    return s_.substr(b, pos_ - b);
  }
  std::string decode(const std::string& raw) const {
    static const std::map<std::string, char> entities{{"amp", '&'}, {"lt", '<'}, {"gt", '>'}, {"quot", '"'}, {"apos", '\''}};
    std::string out;
    for (std::size_t i = 0; i < raw.size(); ++i) {
      if (raw[i] != '&') {
        if (raw[i] == '<') fail("'<' in text");
        out += raw[i];
        continue;
      }
      const auto semi = raw.find(';', i);
      if (semi == std::string::npos) fail("unterminated entity");
      const auto it = entities.find(raw.substr(i + 1, semi - i - 1));
      if (it == entities.end()) fail("unknown entity " + raw.substr(i, semi - i + 1));
      out += it->second;
      i = semi;
    }
    return out;
  }
  XmlElement element() {
    if (!starts("<")) fail("expected '<'");
    ++pos_;
    XmlElement e;
    e.name = name();
    for (;;) {
      skip_ws();
      if (starts("/>")) {
        pos_ += 2;
        return e;
      }
      if (starts(">")) {
        ++pos_;
        break;
      }
      const std::string key = name();
      skip_ws();
      if (!starts("=")) fail("expected '=' after attribute " + key);
      ++pos_;
      skip_ws();
      const char quote = pos_ < s_.size() ? s_[pos_] : '\0';
      if (quote != '"' && quote != '\'') fail("unquoted attribute value");
      const auto end = s_.find(quote, pos_ + 1);
      if (end == std::string::npos) fail("unterminated attribute value");
      if (!e.attrs.emplace(key, decode(s_.substr(pos_ + 1, end - pos_ - 1))).second) fail("duplicate attribute " + key);
      pos_ = end + 1;
    }
    for (;;) {
      const auto lt = s_.find('<', pos_);
      if (lt == std::string::npos) fail("unclosed <" + e.name + ">");
      e.text += decode(s_.substr(pos_, lt - pos_));
      pos_ = lt;
      if (starts("</")) {
        pos_ += 2;
        if (name() != e.name) fail("mismatched end tag of <" + e.name + ">");
        skip_ws();
        if (!starts(">")) fail("expected '>'");
        ++pos_;
        return e;
      }
      if (starts("<!--")) {
        skip_past("-->");
        continue;
      }
      e.children.push_back(element());
    }
  }

  std::string s_;
  std::size_t pos_ = 0;
};

std::vector<std::uint64_t> numbers(const std::string& text) {
  std::vector<std::uint64_t> v;
  std::istringstream in(text);
  for (std::uint64_t x; in >> x;) v.push_back(x);
  return v;
}

// Checks the sidecar against the trajectory; returns the number of time steps it lists.
std::size_t check_xdmf(const std::string& h5_path, const TrajectoryReader& r) {
  const XmlElement root = XmlParser(test::read_file(trajectory_xdmf_path(h5_path))).parse();
  EXPECT_EQ(root.name, "Xdmf");
  const XmlElement& temporal = root.one("Domain").one("Grid");
  EXPECT_EQ(temporal.attrs.at("CollectionType"), "Temporal");
  const auto steps = temporal.all("Grid");
  const std::string file = fs::path(h5_path).filename().string();
  EXPECT_LE(steps.size(), r.num_frames());
  const std::size_t boundary_count = r.boundary().size();
  for (std::size_t k = 0; k < steps.size() && k < r.num_frames(); ++k) {
    const XmlElement& s = *steps[k];
    const TrajectoryFrameInfo info = r.frame_info(k);
    EXPECT_EQ(std::strtod(s.one("Time").attrs.at("Value").c_str(), nullptr), info.time);
    std::map<std::string, const XmlElement*> grids;
    for (const XmlElement* g : s.all("Grid")) grids[g->attrs.at("Name")] = g;
    // A frame without particles has no fluid grid (XDMF readers reject empty arrays).
    EXPECT_EQ(grids.count("fluid"), info.count > 0 ? 1u : 0u);
    if (info.count > 0) {
      const XmlElement& fluid = *grids.at("fluid");
      EXPECT_EQ(fluid.one("Topology").attrs.at("NumberOfElements"), std::to_string(info.count));
      const XmlElement& slab = fluid.one("Geometry").one("DataItem");
      EXPECT_EQ(slab.attrs.at("ItemType"), "HyperSlab");
      const auto items = slab.all("DataItem");
      EXPECT_EQ(items.size(), 2u);
      const auto sel = numbers(items[0]->text);
      EXPECT_EQ(sel.size(), 6u);
      if (sel.size() == 6) {
        // start (row, 0), stride (1, 1), count (N, 3)
        EXPECT_EQ(sel[0], info.offset);
        EXPECT_EQ(sel[1], 0u);
        EXPECT_EQ(sel[2], 1u);
        EXPECT_EQ(sel[3], 1u);
        EXPECT_EQ(sel[4], info.count);
        EXPECT_EQ(sel[5], 3u);
      }
      EXPECT_EQ(items[1]->text, file + ":/fluid/position");
      EXPECT_EQ(items[1]->attrs.at("Dimensions"), std::to_string(info.offset + info.count) + " 3");
      EXPECT_EQ(fluid.all("Attribute").size(), 4u);
    }
    EXPECT_EQ(grids.count("boundary"), boundary_count > 0 ? 1u : 0u);
    if (boundary_count > 0) {
      const XmlElement& b = *grids.at("boundary");
      EXPECT_EQ(b.one("Topology").attrs.at("NumberOfElements"), std::to_string(boundary_count));
      const XmlElement& item = b.one("Geometry").one("DataItem");
      if (r.moving_boundary()) {
        // This frame's rows of /boundary/frame_position.
        EXPECT_EQ(item.attrs.at("ItemType"), "HyperSlab");
        const auto sel = numbers(item.all("DataItem").at(0)->text);
        EXPECT_EQ(sel.size(), 6u);
        if (sel.size() == 6) {
          EXPECT_EQ(sel[0], k * boundary_count);
          EXPECT_EQ(sel[4], boundary_count);
        }
        EXPECT_EQ(item.all("DataItem").at(1)->text, file + ":/boundary/frame_position");
      } else {
        EXPECT_EQ(item.text, file + ":/boundary/position");
      }
    }
  }
  return steps.size();
}

// --- fixture ---------------------------------------------------------------------------------

class Trajectory : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("fgn_trajectory_test_" + std::to_string(getpid()) + "_" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override {
    if (HasFailure()) {
      std::cerr << "files of the failed test kept in " << dir_ << "\n";
      return;
    }
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }
  std::string file(const std::string& name) const { return (dir_ / name).string(); }

  // A finished trajectory of `frames` fixture frames.
  std::string write_fixture(const std::string& name, std::size_t frames, TrajectoryWriterOptions opt = {}) {
    const std::string path = file(name);
    TrajectoryWriter w(path, fixture_metadata(), fixture_boundary(), opt);
    for (std::size_t k = 0; k < frames; ++k) w.write_frame(fixture_frame(k));
    w.close();
    return path;
  }

  fs::path dir_;
};

// Expects fgn::Error from opening `path` (or from reading every frame, if opening succeeds), with
// the file named in the message and `part` in it.
void expect_unreadable(const std::string& path, const std::string& part = {}) {
  try {
    TrajectoryReader r(path);
    for (std::size_t k = 0; k < r.num_frames(); ++k) r.read_frame(k);
    r.boundary();
    ADD_FAILURE() << path << ": read without an error";
  } catch (const Error& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find(path), std::string::npos) << msg;
    EXPECT_NE(msg.find(part), std::string::npos) << "expected '" << part << "' in: " << msg;
  }
}

// --- round trips -------------------------------------------------------------------------------

void expect_round_trip(const std::string& path, std::size_t frames) {
  TrajectoryReader r(path);
  ASSERT_EQ(r.num_frames(), frames);
  for (std::size_t k = 0; k < frames; ++k) {
    const TrajectoryFrame expected = fixture_frame(k);
    const TrajectoryFrame got = r.read_frame(k);
    EXPECT_TRUE(frames_identical(got, expected)) << "frame " << k;
    const TrajectoryFrameInfo info = r.frame_info(k);
    EXPECT_EQ(info.step, expected.step);
    EXPECT_EQ(info.time, expected.time);
    EXPECT_EQ(info.count, expected.size());
  }
}

TEST_F(Trajectory, FramesOfVaryingSizeReadBackBitExact) {
  TrajectoryWriterOptions opt;
  opt.chunk_particles = 16;  // frames span several chunks and share chunks with their neighbours
  const std::string path = write_fixture("frames.h5", 12, opt);
  bool saw_empty = false, saw_large = false;
  for (std::size_t k = 0; k < 12; ++k) {
    saw_empty |= test::fixture_frame_size(k) == 0;
    saw_large |= test::fixture_frame_size(k) > 16;
  }
  ASSERT_TRUE(saw_empty && saw_large);
  expect_round_trip(path, 12);
}

TEST_F(Trajectory, CompressedFramesReadBackBitExact) {
  TrajectoryWriterOptions opt;
  opt.compress = true;
  opt.chunk_particles = 32;
  const std::string path = write_fixture("compressed.h5", 12, opt);
  expect_round_trip(path, 12);
  // Each non-empty frame starts on a chunk of its own (no written chunk is rewritten).
  TrajectoryReader r(path);
  for (std::size_t k = 0; k < r.num_frames(); ++k)
    if (r.frame_info(k).count > 0) {
      EXPECT_EQ(r.frame_info(k).offset % 32, 0u) << k;
    }
  EXPECT_EQ(check_xdmf(path, r), 12u);
}

TEST_F(Trajectory, DefaultChunksAndLargeFrame) {
  const std::string path = file("large.h5");
  TrajectoryFrame big;
  big.step = 7;
  big.time = 1.25;
  for (std::uint32_t i = 0; i < 150000; ++i) {  // crosses the default 65536-particle chunks
    big.position.push_back({test::hashed_float(i), 1.f, -2.f});
    big.velocity.push_back({0.f, test::hashed_float(i + 7), 3.f});
    big.pressure.push_back(test::hashed_float(i + 11));
    big.number_density.push_back(6.5f);
    big.id.push_back(149999 - i);
  }
  {
    TrajectoryWriter w(path, fixture_metadata(), HostParticles{});
    w.write_frame(fixture_frame(0));
    big.step = 100;
    w.write_frame(big);
    EXPECT_EQ(w.frames_written(), 2u);
  }
  TrajectoryReader r(path);
  ASSERT_EQ(r.num_frames(), 2u);
  EXPECT_TRUE(frames_identical(r.read_frame(0), fixture_frame(0)));
  EXPECT_TRUE(frames_identical(r.read_frame(1), big));
  EXPECT_EQ(r.boundary().size(), 0u);
}

TEST_F(Trajectory, MetadataRoundTrip) {
  const std::string path = write_fixture("meta.h5", 1);
  const TrajectoryMetadata in = fixture_metadata();
  const TrajectoryMetadata out = TrajectoryReader(path).metadata();
  EXPECT_EQ(out.scene, in.scene);
  EXPECT_EQ(out.solver, in.solver);
  EXPECT_EQ(out.backend, in.backend);
  EXPECT_EQ(out.git_commit, in.git_commit);
  EXPECT_EQ(out.l0, in.l0);
  EXPECT_EQ(out.dt, in.dt);
  EXPECT_EQ(out.density, in.density);
  EXPECT_EQ(out.viscosity, in.viscosity);
  EXPECT_TRUE(out.gravity == in.gravity);
  EXPECT_TRUE(std::regex_match(out.created, std::regex(R"(\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ)"))) << out.created;
}

TEST_F(Trajectory, BoundaryRoundTripKeepsWallAndDummyInOrder) {
  const std::string path = write_fixture("boundary.h5", 0);
  const HostParticles in = fixture_boundary();
  HostParticles expected;
  for (std::size_t i = 0; i < in.size(); ++i)
    if (in.kind[i] != ParticleKind::fluid) expected.push_back(in.position[i], Vec3{}, in.kind[i]);
  const HostParticles out = TrajectoryReader(path).boundary();
  ASSERT_EQ(out.size(), expected.size());
  for (std::size_t i = 0; i < out.size(); ++i) {
    EXPECT_TRUE(test::same_bits(&out.position[i], &expected.position[i], sizeof(Vec3))) << i;
    EXPECT_TRUE(out.velocity[i] == Vec3{}) << i;
    EXPECT_EQ(out.kind[i], expected.kind[i]) << i;
  }
  EXPECT_EQ(TrajectoryReader(path).num_frames(), 0u);
}

// A moving boundary: its positions at frame k (hashed, so every bit pattern is checked).
std::vector<Vec3> moving_boundary_at(std::size_t k, std::size_t nb) {
  std::vector<Vec3> out;
  for (std::size_t i = 0; i < nb; ++i) {
    const std::uint64_t key = 5000000 + 16 * (k * nb + i);
    out.push_back({test::hashed_float(key), test::hashed_float(key + 1), test::hashed_float(key + 2)});
  }
  return out;
}

TEST_F(Trajectory, MovingBoundaryRoundTripWithEveryFrame) {
  for (bool compress : {false, true}) {
    const std::string path = file(compress ? "moving_z.h5" : "moving.h5");
    TrajectoryWriterOptions opt;
    opt.moving_boundary = true;
    opt.compress = compress;
    opt.chunk_particles = 16;
    const std::size_t nb = fixture_boundary().counts().boundary();
    {
      TrajectoryWriter w(path, fixture_metadata(), fixture_boundary(), opt);
      for (std::size_t k = 0; k < 5; ++k) {
        TrajectoryFrame f = fixture_frame(k);
        f.boundary_position = moving_boundary_at(k, nb);
        w.write_frame(f);
      }
      // A frame without its boundary, or with the wrong count, is refused.
      TrajectoryFrame f = fixture_frame(5);
      EXPECT_THROW(w.write_frame(f), Error);
      f.boundary_position = moving_boundary_at(5, nb - 1);
      EXPECT_THROW(w.write_frame(f), Error);
    }
    // Continued after frame 2 (a resumed run): frames 3 and 4 are written anew, their boundary too.
    {
      TrajectoryWriter w = TrajectoryWriter::reopen(path, fixture_frame(2).step, opt);
      for (std::size_t k = 3; k < 7; ++k) {
        TrajectoryFrame f = fixture_frame(k);
        f.boundary_position = moving_boundary_at(k + 100, nb);
        w.write_frame(f);
      }
    }
    const TrajectoryReader r(path);
    EXPECT_TRUE(r.moving_boundary());
    ASSERT_EQ(r.num_frames(), 7u);
    for (std::size_t k = 0; k < 7; ++k) {
      const TrajectoryFrame got = r.read_frame(k);
      const std::vector<Vec3> want = moving_boundary_at(k < 3 ? k : k + 100, nb);
      TrajectoryFrame expected = fixture_frame(k);
      expected.boundary_position = want;
      EXPECT_TRUE(frames_identical(got, expected)) << k;
      ASSERT_EQ(got.boundary_position.size(), nb);
      EXPECT_TRUE(test::same_bits(got.boundary_position.data(), want.data(), nb * sizeof(Vec3))) << k;
      const HostParticles b = r.boundary_at(k);
      EXPECT_TRUE(test::same_bits(b.position.data(), want.data(), nb * sizeof(Vec3))) << k;
      EXPECT_EQ(b.kind, r.boundary().kind);
    }
    EXPECT_EQ(check_xdmf(path, r), 7u);
  }
  // A static file has none of it, and refuses boundary positions.
  const std::string still = write_fixture("still.h5", 2);
  const TrajectoryReader r(still);
  EXPECT_FALSE(r.moving_boundary());
  EXPECT_TRUE(r.read_frame(1).boundary_position.empty());
  TrajectoryWriter w = TrajectoryWriter::reopen(still, fixture_frame(1).step);
  TrajectoryFrame f = fixture_frame(2);
  f.boundary_position = moving_boundary_at(0, 3);
  EXPECT_THROW(w.write_frame(f), Error);
}

// --- writer rules ------------------------------------------------------------------------------

TEST_F(Trajectory, RefusesToOverwriteUnlessAsked) {
  const std::string path = write_fixture("exists.h5", 2);
  try {
    TrajectoryWriter w(path, fixture_metadata(), fixture_boundary());
    FAIL() << "overwrote an existing file";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("refusing to overwrite"), std::string::npos) << e.what();
  }
  EXPECT_EQ(TrajectoryReader(path).num_frames(), 2u);  // untouched

  // A stray sidecar is protected too.
  const std::string other = file("other.h5");
  std::ofstream(trajectory_xdmf_path(other)) << "mine";
  EXPECT_THROW(TrajectoryWriter(other, fixture_metadata(), fixture_boundary()), Error);
  EXPECT_FALSE(fs::exists(other));

  TrajectoryWriterOptions opt;
  opt.overwrite = true;
  {
    TrajectoryWriter w(path, fixture_metadata(), fixture_boundary(), opt);
    w.write_frame(fixture_frame(5));
  }
  TrajectoryReader r(path);
  ASSERT_EQ(r.num_frames(), 1u);
  EXPECT_TRUE(frames_identical(r.read_frame(0), fixture_frame(5)));
}

TEST_F(Trajectory, WriterRejectsBadFramesAndOptions) {
  EXPECT_THROW(TrajectoryWriter(file("a.xdmf"), fixture_metadata(), {}), Error);
  TrajectoryWriterOptions bad_chunk;
  bad_chunk.chunk_particles = 0;
  EXPECT_THROW(TrajectoryWriter(file("b.h5"), fixture_metadata(), {}, bad_chunk), Error);
  EXPECT_THROW(TrajectoryWriter(file("missing_dir/c.h5"), fixture_metadata(), {}), Error);

  TrajectoryWriter w(file("d.h5"), fixture_metadata(), fixture_boundary());
  TrajectoryFrame f = fixture_frame(1);
  f.pressure.pop_back();
  EXPECT_THROW(w.write_frame(f), Error);
  w.write_frame(fixture_frame(2));
  EXPECT_THROW(w.write_frame(fixture_frame(2)), Error);  // step does not increase
  TrajectoryFrame nan_time = fixture_frame(3);
  nan_time.time = std::nan("");
  EXPECT_THROW(w.write_frame(nan_time), Error);
  w.write_frame(fixture_frame(4));
  EXPECT_EQ(w.frames_written(), 2u);
  w.close();
  EXPECT_THROW(w.write_frame(fixture_frame(5)), Error);
  TrajectoryReader r(file("d.h5"));
  ASSERT_EQ(r.num_frames(), 2u);
  EXPECT_TRUE(frames_identical(r.read_frame(1), fixture_frame(4)));
}

// --- kill safety -------------------------------------------------------------------------------

// Byte 11 of an HDF5 version-3 superblock holds the file consistency flags: bit 0 "open for
// writing", bit 2 "open by a SWMR writer". Set after a kill, they show that it landed inside a frame
// write (between frames the writer has the file closed).
int superblock_flags(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  char b[12] = {};
  in.read(b, sizeof b);
  EXPECT_EQ(static_cast<int>(b[8]), 3) << "superblock version";
  return static_cast<unsigned char>(b[11]);
}

// Runs the helper writing frames until `kill_after` are reported, SIGKILLs it, and checks that every
// reported frame reads back exactly. Returns the superblock flags the kill left.
int kill_and_check(const std::string& path, bool compress, int kill_after, int sleep_ms, bool read_live,
                   std::chrono::microseconds delay) {
  std::vector<std::string> argv{writer_tool, "write", path, "0", "--chunk", "64"};
  if (compress) argv.push_back("--compress");
  if (sleep_ms) argv.insert(argv.end(), {"--sleep-ms", std::to_string(sleep_ms)});
  Child child(argv);
  int reported = -1;
  std::string line;
  const auto take_line = [&] {
    EXPECT_EQ(line, "frame " + std::to_string(reported + 1));
    ++reported;
  };
  while (reported + 1 < kill_after) {
    if (!child.read_line(line, std::chrono::seconds(60))) {
      ADD_FAILURE() << "the writer stopped after " << reported + 1 << " frames";
      return -1;
    }
    take_line();
    if (read_live && reported == 2) {
      // A reader opened while the writer runs sees at least the frames finished so far.
      TrajectoryReader live(path);
      EXPECT_GE(live.num_frames(), 3u);
      for (std::size_t k = 0; k < live.num_frames(); ++k)
        EXPECT_TRUE(frames_identical(live.read_frame(k), fixture_frame(k))) << "live frame " << k;
    }
  }
  // The delay spreads the kills over the frame that follows (a frame takes about a millisecond).
  std::this_thread::sleep_for(delay);
  child.kill_now();
  while (child.read_line(line, std::chrono::milliseconds(0))) take_line();  // reported before it died
  const int flags = superblock_flags(path);

  TrajectoryReader r(path);
  const std::size_t finished = static_cast<std::size_t>(reported + 1);
  // Every reported frame is there; at most the one in flight had also finished unreported.
  EXPECT_GE(r.num_frames(), finished);
  EXPECT_LE(r.num_frames(), finished + 1);
  for (std::size_t k = 0; k < r.num_frames(); ++k)
    EXPECT_TRUE(frames_identical(r.read_frame(k), fixture_frame(k))) << "frame " << k;
  EXPECT_EQ(r.metadata().scene, fixture_metadata().scene);
  EXPECT_EQ(r.boundary().size(), 32u);
  // The sidecar lists the frames up to the last one it was rewritten for; the reader can bring it
  // up to date.
  const std::size_t listed = check_xdmf(path, r);
  EXPECT_GE(listed, finished);
  EXPECT_LE(listed, r.num_frames());
  r.write_xdmf();
  EXPECT_EQ(check_xdmf(path, r), r.num_frames());
  return flags;
}

TEST_F(Trajectory, KilledWriterLeavesEveryFinishedFrameReadable) {
  // Written back to back, frames spend much of their time inside the HDF5 writes, so kills land
  // both inside a frame and between frames; the loop goes on until both were seen.
  int inside = 0, between = 0, runs = 0;
  for (bool compress : {false, true}) {
    for (int i = 0; i < 16 && !(i >= 4 && inside > 0 && between > 0); ++i, ++runs) {
      SCOPED_TRACE("run " + std::to_string(runs) + (compress ? " compressed" : ""));
      const int flags = kill_and_check(file("killed_" + std::to_string(runs) + ".h5"), compress,
                                       3 + (i * 7) % 30, 0, runs == 0, std::chrono::microseconds((i * 397) % 2500));
      ASSERT_GE(flags, 0);
      (flags != 0 ? inside : between)++;
      if (HasFailure()) return;
    }
  }
  // With a pause after each frame (a run computing between its frames).
  for (int i = 0; i < 3; ++i, ++runs) {
    SCOPED_TRACE("run " + std::to_string(runs) + " with pauses");
    const int flags = kill_and_check(file("killed_" + std::to_string(runs) + ".h5"), i == 1, 3 + i, 2, false,
                                     std::chrono::microseconds(700 * i));
    (flags != 0 ? inside : between)++;
  }
  RecordProperty("kills_inside_a_frame", inside);
  RecordProperty("kills_between_frames", between);
  EXPECT_GT(inside, 0) << "no kill landed inside a frame write in " << runs << " runs";
  EXPECT_GT(between, 0) << "no kill landed between frames in " << runs << " runs";
}

// Checks the file a writer left after reporting `reported` finished frames: every one of them
// reads back exactly, and at most the one in flight besides is there.
void expect_finished_frames(const std::string& path, int reported) {
  if (reported == 0) {
    // Killed while creating the file: any outcome but a crash or a wrong frame is fine.
    try {
      TrajectoryReader r(path);
      for (std::size_t k = 0; k < r.num_frames(); ++k)
        EXPECT_TRUE(frames_identical(r.read_frame(k), fixture_frame(k))) << "frame " << k;
    } catch (const Error&) {
    }
    return;
  }
  TrajectoryReader r(path);
  EXPECT_GE(r.num_frames(), static_cast<std::size_t>(reported));
  EXPECT_LE(r.num_frames(), static_cast<std::size_t>(reported) + 1);
  for (std::size_t k = 0; k < r.num_frames(); ++k)
    EXPECT_TRUE(frames_identical(r.read_frame(k), fixture_frame(k))) << "frame " << k;
}

// A kill can also land inside a write() and leave it half done (Linux stops between pages). The
// helper runs under a shim that tears its N-th write at the first page boundary and kills it, for
// every write of a short run that crosses a page boundary, and for a sample of the others (which
// the shim kills before they write anything). Tiny chunks make the chunk index grow quickly, as a
// long run's would: HDF5 rewrites its blocks in place, and a torn block loses older frames' chunks
// unless, as the writer arranges (paged aggregation), no such block crosses a page boundary.
TEST_F(Trajectory, TornWritesLeaveEveryFinishedFrameReadable) {
  for (bool compress : {false, true}) {
    SCOPED_TRACE(compress ? "compressed" : "uncompressed");
    std::vector<std::string> args{writer_tool, "write", "", "12", "--chunk", "2"};
    if (compress) args.push_back("--compress");
    const std::string preload = std::string("LD_PRELOAD=") + tear_writes_shim;
    const std::string log = file(compress ? "writes_c.log" : "writes.log");
    args[2] = file(compress ? "logged_c.h5" : "logged.h5");
    {
      Child logged(args, {preload, "FGN_TEAR_LOG=" + log});
      ASSERT_EQ(logged.wait(), 0);
    }
    std::vector<long> targets;
    {
      std::ifstream in(log);
      long index = 0, bytes = 0;
      long long offset = 0;
      while (in >> index >> offset >> bytes)
        if (offset % 4096 + bytes > 4096 || index % 97 == 0) targets.push_back(index);
    }
    ASSERT_GT(targets.size(), 40u);
    for (long target : targets) {
      SCOPED_TRACE("write " + std::to_string(target));
      const std::string path = file("torn.h5");
      fs::remove(path);
      fs::remove(trajectory_xdmf_path(path));
      args[2] = path;
      Child child(args, {preload, "FGN_TEAR_AT=" + std::to_string(target)});
      int reported = 0;
      std::string line;
      while (child.read_line(line, std::chrono::seconds(60))) ++reported;
      EXPECT_NE(child.wait(), 0) << "the shim did not kill the writer";
      expect_finished_frames(path, reported);
      if (HasFailure()) {
        fs::copy_file(path, file("torn_failed_" + std::to_string(target) + ".h5"));
        return;
      }
    }
  }
}

TEST_F(Trajectory, HelperFinishesCleanly) {
  const std::string path = file("helper.h5");
  EXPECT_EQ(run_tool({"write", path, "6"}), 0);
  expect_round_trip(path, 6);
}

// --- damaged and foreign files -----------------------------------------------------------------

void copy_truncated(const std::string& from, const std::string& to, std::uintmax_t size) {
  fs::copy_file(from, to, fs::copy_options::overwrite_existing);
  fs::resize_file(to, size);
}

TEST_F(Trajectory, TruncatedFilesGiveErrors) {
  const std::string good = write_fixture("good.h5", 8);
  const std::uintmax_t size = fs::file_size(good);
  for (std::uintmax_t cut : {std::uintmax_t{0}, std::uintmax_t{5}, std::uintmax_t{100}, std::uintmax_t{1000},
                             size / 3, size / 2, size - 200, size - 1}) {
    const std::string path = file("cut_" + std::to_string(cut) + ".h5");
    copy_truncated(good, path, cut);
    SCOPED_TRACE(path);
    expect_unreadable(path);
  }
}

TEST_F(Trajectory, TruncatedKilledFileGivesErrorsNotZeros) {
  // A file left by a writer killed inside a frame keeps its "open for writing" flags, and HDF5
  // then skips its end-of-file check: the reader must notice lost data itself.
  const std::string path = file("killed_cut.h5");
  {
    Child child({writer_tool, "write", path, "0", "--chunk", "64"});
    std::string line;
    for (int i = 0; i < 30; ++i) ASSERT_TRUE(child.read_line(line, std::chrono::seconds(60)));
    child.kill_now();
  }
  const std::uintmax_t size = fs::file_size(path);
  for (std::uintmax_t cut : {size / 2, size * 3 / 4, size - 600}) {
    const std::string cut_path = file("killed_cut_" + std::to_string(cut) + ".h5");
    copy_truncated(path, cut_path, cut);
    SCOPED_TRACE(cut_path);
    try {
      TrajectoryReader r(cut_path);
      for (std::size_t k = 0; k < r.num_frames(); ++k) {
        // Either the frame is intact or reading it fails; never silently different data.
        TrajectoryFrame f;
        try {
          f = r.read_frame(k);
        } catch (const Error&) {
          continue;
        }
        EXPECT_TRUE(frames_identical(f, fixture_frame(k))) << "frame " << k;
      }
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(cut_path), std::string::npos) << e.what();
    }
  }
}

TEST_F(Trajectory, GarbageAndForeignFilesGiveErrors) {
  expect_unreadable(file("does_not_exist.h5"), "no such file");
  expect_unreadable(dir_.string(), "not a regular file");

  std::mt19937 rng(42);
  std::string garbage(20000, '\0');
  for (char& c : garbage) c = static_cast<char>(rng());
  std::ofstream(file("garbage.h5"), std::ios::binary) << garbage;
  expect_unreadable(file("garbage.h5"), "not an HDF5 file");
  std::ofstream(file("empty.h5"), std::ios::binary).close();
  expect_unreadable(file("empty.h5"), "not an HDF5 file");

  // The HDF5 signature followed by garbage.
  std::ofstream(file("signature.h5"), std::ios::binary) << std::string("\x89HDF\r\n\x1a\n", 8) << garbage;
  expect_unreadable(file("signature.h5"));

  // A good file with its metadata (first 2 KiB after the superblock) overwritten.
  const std::string good = write_fixture("good.h5", 3);
  const std::string smashed = file("smashed.h5");
  fs::copy_file(good, smashed);
  {
    std::fstream f(smashed, std::ios::binary | std::ios::in | std::ios::out);
    f.seekp(48);
    f.write(garbage.data(), 2048);
  }
  expect_unreadable(smashed);
}

TEST_F(Trajectory, WrongFormatOrVersionGivesErrors) {
  const std::string good = write_fixture("good.h5", 2);
  const auto variant = [&](const std::string& name) {
    const std::string p = file(name);
    fs::copy_file(good, p);
    return p;
  };
  const std::string v2 = variant("v2.h5");
  ASSERT_EQ(run_tool({"set-attr-int64", v2, "format_version", "2"}), 0);
  expect_unreadable(v2, "unsupported trajectory format_version 2");

  const std::string v_str = variant("vstr.h5");
  ASSERT_EQ(run_tool({"set-attr-string", v_str, "format_version", "1"}), 0);
  expect_unreadable(v_str, "format_version");

  const std::string other = variant("other.h5");
  ASSERT_EQ(run_tool({"set-attr-string", other, "format", "something-else"}), 0);
  expect_unreadable(other, "not an fgn trajectory file");

  const std::string no_format = variant("noformat.h5");
  ASSERT_EQ(run_tool({"delete-attr", no_format, "format"}), 0);
  expect_unreadable(no_format, "no 'format' attribute");
  const std::string no_dt = variant("nodt.h5");
  ASSERT_EQ(run_tool({"delete-attr", no_dt, "dt"}), 0);
  expect_unreadable(no_dt, "attribute 'dt' is missing");
  const std::string units = variant("units.h5");
  ASSERT_EQ(run_tool({"set-attr-string", units, "units", "CGS"}), 0);
  expect_unreadable(units, "units");
  const std::string gravity = variant("gravity.h5");
  ASSERT_EQ(run_tool({"set-attr-string", gravity, "gravity", "down"}), 0);
  expect_unreadable(gravity, "gravity");
}

TEST_F(Trajectory, WrongDatasetsGiveErrors) {
  const std::string good = write_fixture("good.h5", 4);
  const std::size_t rows = [] {
    std::size_t n = 0;
    for (std::size_t k = 0; k < 4; ++k) n += test::fixture_frame_size(k);
    return n;
  }();
  const auto variant = [&](const std::string& name, const std::vector<std::string>& edit) {
    const std::string p = file(name);
    fs::copy_file(good, p);
    std::vector<std::string> args{edit[0], p};
    args.insert(args.end(), edit.begin() + 1, edit.end());
    EXPECT_EQ(run_tool(args), 0) << name;
    return p;
  };
  const std::string r = std::to_string(rows);
  expect_unreadable(variant("f64.h5", {"replace-dataset", "/fluid/position", "float64", r, "3"}),
                    "dtype is float64, expected float32");
  expect_unreadable(variant("cols.h5", {"replace-dataset", "/fluid/velocity", "float32", r, "2"}),
                    "shape is (" + r + ", 2), expected (n, 3)");
  expect_unreadable(variant("rank.h5", {"replace-dataset", "/fluid/pressure", "float32", r, "1"}),
                    "expected (n,)");
  expect_unreadable(variant("ids.h5", {"replace-dataset", "/fluid/id", "int64", r}), "dtype is int64, expected uint32");
  expect_unreadable(variant("nocount.h5", {"delete", "/frames/count"}), "/frames/count: the dataset is missing");
  expect_unreadable(variant("nofluid.h5", {"delete", "/fluid"}), "/fluid/position: the dataset is missing");
  expect_unreadable(variant("kind.h5", {"replace-dataset", "/boundary/kind", "uint8", "3"}), "/boundary/kind has 3");
  expect_unreadable(variant("kindval.h5", {"replace-dataset", "/boundary/kind", "uint8", "32"}),
                    "is not a boundary kind");

  // Inconsistent frame tables.
  expect_unreadable(variant("beyond.h5", {"set-int64", "/frames/count", "3", "100000"}), "lie beyond the /fluid arrays");
  expect_unreadable(variant("overlap.h5", {"set-int64", "/frames/offset", "1", "0"}), "overlaps the previous frame");
  expect_unreadable(variant("negative.h5", {"set-int64", "/frames/offset", "2", "-5"}), "negative offset");
  expect_unreadable(variant("hole.h5", {"set-int64", "/frames/count", "1", "-1"}), "unwritten entry");
  expect_unreadable(variant("steps.h5", {"set-int64", "/frames/step", "2", "0"}), "steps do not increase");
  // A trailing unwritten entry is an unfinished frame, not an error.
  TrajectoryReader last(variant("unfinished.h5", {"set-int64", "/frames/count", "3", "-1"}));
  EXPECT_EQ(last.num_frames(), 3u);
}

TEST_F(Trajectory, FrameIndexOutOfRangeGivesError) {
  TrajectoryReader r(write_fixture("range.h5", 3));
  EXPECT_NO_THROW(r.read_frame(2));
  try {
    r.read_frame(3);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("frame 3 out of range (the file has 3 frames)"), std::string::npos) << e.what();
  }
  EXPECT_THROW(r.frame_info(7), Error);
}

// --- XDMF --------------------------------------------------------------------------------------

TEST_F(Trajectory, XdmfSidecarListsExactlyTheFinishedFrames) {
  const std::string path = file("sidecar.h5");
  TrajectoryWriterOptions opt;
  opt.chunk_particles = 16;
  TrajectoryWriter w(path, fixture_metadata(), fixture_boundary(), opt);
  for (std::size_t k = 0; k < 9; ++k) {
    {
      TrajectoryReader r(path);
      EXPECT_EQ(check_xdmf(path, r), k);  // valid after the constructor and after every frame
    }
    w.write_frame(fixture_frame(k));
  }
  TrajectoryReader r(path);
  EXPECT_EQ(check_xdmf(path, r), 9u);
  EXPECT_FALSE(fs::exists(trajectory_xdmf_path(path) + ".tmp"));
  EXPECT_EQ(trajectory_xdmf_path("/a/b/run.h5"), "/a/b/run.xdmf");

  // The reader regenerates the writer's sidecar byte for byte.
  const std::string written = test::read_file(trajectory_xdmf_path(path));
  fs::remove(trajectory_xdmf_path(path));
  r.write_xdmf();
  EXPECT_EQ(test::read_file(trajectory_xdmf_path(path)), written);

  // With the option off there is no sidecar until the reader writes one.
  TrajectoryWriterOptions no_xdmf;
  no_xdmf.xdmf = false;
  const std::string bare = write_fixture("bare.h5", 4, no_xdmf);
  EXPECT_FALSE(fs::exists(trajectory_xdmf_path(bare)));
  TrajectoryReader rb(bare);
  rb.write_xdmf();
  EXPECT_EQ(check_xdmf(bare, rb), 4u);
}

// --- h5py (optional) -----------------------------------------------------------------------------

TEST_F(Trajectory, ReadableWithH5py) {
  const char* python = "/usr/bin/python3";
  if (access(python, X_OK) != 0 || std::system("/usr/bin/python3 -c 'import h5py, numpy' >/dev/null 2>&1") != 0)
    GTEST_SKIP() << "no /usr/bin/python3 with h5py and numpy";
  const std::string finished = write_fixture("h5py.h5", 5);
  // A writer killed between frames (waiting after frame 3) leaves a closed file, which plain
  // h5py.File(path, "r") opens.
  const std::string killed = file("h5py_killed.h5");
  {
    Child child({writer_tool, "write", killed, "0", "--hang-after", "3"});
    std::string line;
    for (int i = 0; i < 4; ++i) ASSERT_TRUE(child.read_line(line, std::chrono::seconds(60)));
    child.kill_now();
  }
  const std::string script = file("check.py");
  std::ofstream(script) << R"(import sys, h5py, numpy as np
def check(path, frames, swmr):
    with h5py.File(path, 'r', swmr=swmr) as f:
        assert f.attrs['format'] == 'fgn-trajectory', f.attrs['format']
        assert int(f.attrs['format_version']) == 1
        count = f['frames/count'][:]
        n = int(np.sum(count >= 0))
        assert n == frames, (n, frames)
        for k in range(n):
            o, c = int(f['frames/offset'][k]), int(count[k])
            x = f['fluid/position'][o:o + c]
            assert x.shape == (c, 3) and x.dtype == np.float32
        assert f['boundary/position'].shape == (32, 3)
check(sys.argv[1], 5, False)
check(sys.argv[2], 4, False)
check(sys.argv[2], 4, True)
)";
  const std::string cmd = std::string(python) + " " + script + " " + finished + " " + killed;
  EXPECT_EQ(std::system(cmd.c_str()), 0) << cmd;
}

}  // namespace
}  // namespace fgn
