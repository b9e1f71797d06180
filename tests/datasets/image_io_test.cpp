#include "trocar/datasets/image_io.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>

#include "trocar/common/status.hpp"
#include "trocar/datasets/all_or_nothing.hpp"

namespace trocar::datasets {
namespace {

namespace fs = std::filesystem;

fs::path TempDir(const char* name) {
  const fs::path d = fs::temp_directory_path() / ("trocar_test_" + std::string(name));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

TEST(ImageIo, FloatTiffRoundTripsBitExactly) {
  const fs::path d = TempDir("tiff");
  std::vector<float> v(7 * 11);
  for (std::size_t k = 0; k < v.size(); ++k) v[k] = 0.001f * static_cast<float>(k) + 1e-7f;
  v[5] = INFINITY;
  v[6] = NAN;
  WriteFloatTiff(d / "a.tiff", 7, 11, v);
  const FloatImage img = ReadFloatTiff(d / "a.tiff");
  ASSERT_EQ(img.rows, 7);
  ASSERT_EQ(img.cols, 11);
  for (std::size_t k = 0; k < v.size(); ++k) {
    if (std::isnan(v[k])) {
      EXPECT_TRUE(std::isnan(img.data[k]));
    } else {
      EXPECT_EQ(img.data[k], v[k]) << k;
    }
  }
  EXPECT_THROW(ReadFloatTiff(d / "missing.tiff"), Error);
  std::ofstream(d / "junk.tiff") << "junk";
  EXPECT_THROW(ReadFloatTiff(d / "junk.tiff"), Error);
}

TEST(ImageIo, AllOrNothingLeavesNothingOnFailure) {
  const fs::path d = TempDir("atomic");
  const std::vector<float> v(4, 1.0f);
  EXPECT_THROW(WriteAllOrNothing({{d / "a.tiff", [&](const fs::path& p) { WriteFloatTiff(p, 2, 2, v); }},
                                  {d / "b.json", [](const fs::path&) { throw Error("boom"); }}}),
               Error);
  EXPECT_TRUE(fs::is_empty(d));
  WriteAllOrNothing({{d / "a.tiff", [&](const fs::path& p) { WriteFloatTiff(p, 2, 2, v); }},
                     {d / "a.png", [&](const fs::path& p) { WriteColourPng(p, 2, 2, v, 0.f, 2.f); }}});
  EXPECT_TRUE(fs::exists(d / "a.tiff"));
  EXPECT_TRUE(fs::exists(d / "a.png"));
  EXPECT_EQ(std::distance(fs::directory_iterator(d), fs::directory_iterator()), 2);
}

// Folders created for the files are removed with them; errors name the target, not the temporary
// file, and keep their kind (a ConfigError stays one: exit 2, not 1).
TEST(ImageIo, AllOrNothingRemovesTheFoldersItMadeAndNamesTheTarget) {
  const fs::path d = TempDir("atomic_dirs");
  try {
    WriteAllOrNothing({{d / "x" / "y" / "a.json", TextFile("{}")},
                       {d / "x" / "b.json", [](const fs::path& p) { throw ConfigError(p.string() + ": refused"); }}});
    ADD_FAILURE();
  } catch (const ConfigError& e) {
    EXPECT_EQ(std::string(e.what()), (d / "x" / "b.json").string() + ": refused");
  }
  EXPECT_TRUE(fs::is_empty(d));
  WriteAllOrNothing({{d / "x" / "y" / "a.json", TextFile("{}")}});
  EXPECT_TRUE(fs::exists(d / "x" / "y" / "a.json"));
  // A folder where a file is to go is bad input (exit 2), not a failed rename.
  EXPECT_THROW(WriteAllOrNothing({{d / "x", TextFile("{}")}}), ConfigError);
  EXPECT_TRUE(fs::is_directory(d / "x"));
}

// A StagedFiles destroyed before Commit leaves nothing; committed, every file is in place.
TEST(ImageIo, StagedFilesCommitOrLeaveNothing) {
  const fs::path d = TempDir("staged_files");
  {
    StagedFiles stage;
    stage.Add(d / "a.txt", TextFile("a"));
    stage.Add(d / "b.txt", TextFile("b"));
    EXPECT_FALSE(fs::exists(d / "a.txt"));
  }
  EXPECT_TRUE(fs::is_empty(d));
  StagedFiles stage;
  stage.Add(d / "a.txt", TextFile("a"));
  stage.Add(d / "b.txt", TextFile("b"));
  stage.Commit();
  EXPECT_EQ(std::distance(fs::directory_iterator(d), fs::directory_iterator()), 2);
}

// A staged folder appears only at Commit, replaces an earlier output of the same kind (its marker
// file present) and refuses to replace anything else.
TEST(ImageIo, StagedDirectoryAppearsWholeAndReplacesOnlyItsOwnKind) {
  const fs::path d = TempDir("staged_dir");
  {
    StagedDirectory out(d / "rec", "sequence.json");
    WriteFileChecked(out.path() / "sequence.json", "{}");
    EXPECT_FALSE(fs::exists(d / "rec"));
  }
  EXPECT_TRUE(fs::is_empty(d));
  {
    StagedDirectory out(d / "rec", "sequence.json");
    WriteFileChecked(out.path() / "sequence.json", "1");
    out.Commit();
  }
  {
    StagedDirectory out(d / "rec", "sequence.json");  // replaces the earlier recording
    WriteFileChecked(out.path() / "sequence.json", "2");
    out.Commit();
  }
  EXPECT_EQ(std::distance(fs::directory_iterator(d), fs::directory_iterator()), 1);
  std::ifstream f(d / "rec" / "sequence.json");
  std::string text;
  f >> text;
  EXPECT_EQ(text, "2");
  fs::create_directories(d / "mine");
  WriteFileChecked(d / "mine" / "notes.txt", "keep");
  EXPECT_THROW(StagedDirectory(d / "mine", "sequence.json"), ConfigError);
  EXPECT_TRUE(fs::exists(d / "mine" / "notes.txt"));
}

}  // namespace
}  // namespace trocar::datasets
