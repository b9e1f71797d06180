#include "trocar/datasets/image_io.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>

#include "trocar/common/status.hpp"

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

}  // namespace
}  // namespace trocar::datasets
