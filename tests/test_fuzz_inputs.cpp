// Generated-corpus fuzzing of the input readers: thousands of mutations of the shipped scene files
// through the scene parser, and model files cut at every length through the model reader. Every input
// must either be accepted or refused with fgn::Error (a message naming the file); nothing may crash,
// hang or throw anything else. Seeded, so a failure reproduces. Valid HDF5 files (a model, a
// trajectory) with one field deleted, reshaped, filled with NaN or retyped (tools/hdf5_mutate.cpp), for
// every field in turn. The libFuzzer targets of tests/fuzz go further on the text and zip readers.
#include <gtest/gtest.h>

#include <cctype>
#include <cstdlib>
#include <sys/wait.h>
#include <fstream>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "fgn/error.hpp"
#include "fgn/nn/model.hpp"
#include "fgn/scene.hpp"
#include "fgn/trajectory.hpp"
#include "test_fgn_util.hpp"
#include "test_util.hpp"

namespace fgn {
namespace {

// One random edit of a JSON text: cut a range, insert JSON punctuation, replace a number or string by
// an odd value, or duplicate a piece.
std::string mutate(const std::string& s, std::mt19937& rng) {
  static const std::vector<std::string> values = {"-1",   "0",    "1e40", "-0.0", "1e-30", "NaN",  "\"x\"", "null",
                                                  "true", "[]",   "{}",   "[1]",  "-1e9",  "2.5",  "\"\"",   "1e308",
                                                  "[0,0]", "[1,2,3,4]", "\"box\"", "\"sphere\"", "99999999999999999999"};
  static const std::string punct = "{}[],:\"-.e0123456789 ";
  if (s.empty()) return s;
  std::uniform_int_distribution<std::size_t> pos(0, s.size() - 1);
  std::string t = s;
  switch (rng() % 5) {
    case 0: {  // cut
      const std::size_t a = pos(rng), n = 1 + rng() % 12;
      t.erase(a, n);
      break;
    }
    case 1: {  // insert a punctuation character
      t.insert(pos(rng), 1, punct[rng() % punct.size()]);
      break;
    }
    case 2:    // replace the token under a random position by an odd value
    case 3: {
      std::size_t a = pos(rng);
      while (a > 0 && (std::isalnum(static_cast<unsigned char>(t[a - 1])) || t[a - 1] == '.' || t[a - 1] == '-' ||
                       t[a - 1] == '_'))
        --a;
      std::size_t b = a;
      while (b < t.size() && (std::isalnum(static_cast<unsigned char>(t[b])) || t[b] == '.' || t[b] == '-' || t[b] == '_'))
        ++b;
      t.replace(a, b - a, values[rng() % values.size()]);
      break;
    }
    default: {  // duplicate a piece
      const std::size_t a = pos(rng), n = std::min<std::size_t>(1 + rng() % 40, t.size() - a);
      t.insert(pos(rng), t.substr(a, n));
      break;
    }
  }
  return t;
}

TEST(Fuzz, SceneParserAcceptsOrRefusesEveryMutation) {
  const std::vector<std::string> files = {"scenes/dam_collapse_4k.json", "scenes/water_fall_25k.json",
                                          "scenes/test/case0.json", "scenes/training/case00.json",
                                          "scenes/hydrostatic_tank.json"};
  std::mt19937 rng(20261215);
  int accepted = 0, refused = 0;
  for (const std::string& f : files) {
    const std::string base = test::read_file(test::source_path(f));
    ASSERT_FALSE(base.empty()) << f;
    for (int k = 0; k < 3000; ++k) {
      std::string text = base;
      const int edits = 1 + static_cast<int>(rng() % 3);
      for (int e = 0; e < edits; ++e) text = mutate(text, rng);
      try {
        const Scene s = parse_scene(text, "fuzz.json");
        // Accepted scenes are valid: the checks of the parser hold.
        EXPECT_GT(s.physics.l0, 0.f);
        EXPECT_GT(s.physics.dt, 0.f);
        EXPECT_GE(s.output.every, 1);
        ++accepted;
      } catch (const Error& e) {
        EXPECT_NE(std::string(e.what()).find("fuzz.json"), std::string::npos) << e.what();
        ++refused;
      } catch (const std::exception& e) {
        ADD_FAILURE() << f << " mutation " << k << ": not an fgn::Error: " << e.what() << "\n" << text;
      }
    }
  }
  // The corpus exercises both outcomes.
  EXPECT_GT(accepted, 500);
  EXPECT_GT(refused, 5000);
}

TEST(Fuzz, ModelReaderRefusesEveryTruncation) {
  const nn::FgnModel m = test::untrained_model(0.05f, 1);
  const std::string path = std::string(FGN_BINARY_DIR) + "/fuzz_model.h5";
  nn::save_model(path, m, true);
  const std::string bytes = test::read_file(path);
  ASSERT_GT(bytes.size(), 1000u);
  const std::string cut = std::string(FGN_BINARY_DIR) + "/fuzz_model_cut.h5";
  std::mt19937 rng(7);
  for (int k = 0; k < 60; ++k) {
    const std::size_t n = k == 0 ? 0 : rng() % bytes.size();
    std::ofstream(cut, std::ios::binary | std::ios::trunc) << bytes.substr(0, n);
    try {
      nn::load_model(cut);
      ADD_FAILURE() << "a model cut at " << n << " of " << bytes.size() << " bytes was accepted";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("fuzz_model_cut.h5"), std::string::npos) << e.what();
    } catch (const std::exception& e) {
      ADD_FAILURE() << "cut at " << n << ": not an fgn::Error: " << e.what();
    }
  }
}

// Runs `check` on every structured mutation of `file`; returns how many were refused with fgn::Error
// (the others were accepted). Any other exception is a failure; a crash ends the test binary.
template <class Check>
int refusals_of_every_mutation(const std::string& file, const std::string& mutated, Check&& check, int& mutations) {
  int refused = 0;
  for (mutations = 0;; ++mutations) {
    const std::string cmd = std::string(FGN_TEST_HDF5_MUTATE) + " " + file + " " + mutated + " " +
                            std::to_string(mutations) + " > " + mutated + ".log 2>&1";
    const int rc = std::system(cmd.c_str());
    if (WIFEXITED(rc) && WEXITSTATUS(rc) == 3) break;
    if (!WIFEXITED(rc) || WEXITSTATUS(rc) != 0) {
      ADD_FAILURE() << "the mutation tool failed at " << mutations << ": " << test::read_file(mutated + ".log");
      break;
    }
    try {
      check(mutated);
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(mutated), std::string::npos) << e.what();
      ++refused;
    } catch (const std::exception& e) {
      ADD_FAILURE() << test::read_file(mutated + ".log") << ": not an fgn::Error: " << e.what();
    }
  }
  return refused;
}

TEST(Fuzz, ModelReaderSurvivesEveryFieldMutation) {
  const nn::FgnModel m = test::untrained_model(0.05f, 1);
  const std::string path = std::string(FGN_BINARY_DIR) + "/fuzz_mutate_model.h5";
  nn::save_model(path, m, true);
  int mutations = 0;
  const int refused = refusals_of_every_mutation(
      path, std::string(FGN_BINARY_DIR) + "/fuzz_mutated_model.h5", [](const std::string& f) { (void)nn::load_model(f); },
      mutations);
  EXPECT_GT(mutations, 40);
  // Deleting, reshaping or retyping a weight can never give a usable model.
  EXPECT_GT(refused, mutations / 2);
}

TEST(Fuzz, TrajectoryReaderSurvivesEveryFieldMutation) {
  const std::string path = std::string(FGN_BINARY_DIR) + "/fuzz_mutate_run.h5";
  HostParticles boundary;
  boundary.push_back({0, 0, 0}, {}, ParticleKind::wall);
  boundary.push_back({0, 0, -0.05f}, {}, ParticleKind::dummy);
  {
    TrajectoryWriterOptions o;
    o.overwrite = true;
    o.xdmf = false;
    TrajectoryMetadata md;
    md.scene = "fuzz";
    md.l0 = 0.05;
    md.dt = 0.002;
    TrajectoryWriter w(path, md, boundary, o);
    for (int f = 0; f < 3; ++f) {
      TrajectoryFrame fr;
      fr.step = 10 * f;
      fr.time = 0.02 * f;
      for (std::uint32_t i = 0; i < 4; ++i) {
        fr.position.push_back({0.05f * i, 0, 0.05f});
        fr.velocity.push_back({});
        fr.pressure.push_back(1.f);
        fr.number_density.push_back(14.f);
        fr.id.push_back(i);
      }
      w.write_frame(fr);
    }
  }
  int mutations = 0;
  const int refused = refusals_of_every_mutation(
      path, std::string(FGN_BINARY_DIR) + "/fuzz_mutated_run.h5",
      [](const std::string& f) {
        const TrajectoryReader r(f);
        (void)r.boundary();
        for (std::size_t k = 0; k < r.num_frames(); ++k) (void)r.read_frame(k);
      },
      mutations);
  EXPECT_GT(mutations, 20);
  EXPECT_GT(refused, mutations / 2);
}

}  // namespace
}  // namespace fgn
