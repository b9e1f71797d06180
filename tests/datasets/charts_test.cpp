#include "trocar/datasets/charts.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <cmath>
#include <random>
#include <string>

namespace trocar::datasets {
namespace {

// Three significant digits in the unit that suits the value, against hand-worked cases.
TEST(Charts, QuantitiesAreFormattedForPeople) {
  EXPECT_EQ(FormatQuantity(0.00572155831, Quantity::kLength), "5.72 mm");
  EXPECT_EQ(FormatQuantity(26550.752e-6, Quantity::kDuration), "26.6 ms");
  EXPECT_EQ(FormatQuantity(2.06e-6, Quantity::kDuration), "2.06 µs");
  EXPECT_EQ(FormatQuantity(0.46, Quantity::kLength), "460 mm");
  EXPECT_EQ(FormatQuantity(0.9997, Quantity::kLength), "1.00 m");  // 999.7 mm rounds up a unit
  EXPECT_EQ(FormatQuantity(-0.0026, Quantity::kLength), "-2.60 mm");
  EXPECT_EQ(FormatQuantity(0.25, Quantity::kSpeed), "250 mm/s");
  EXPECT_EQ(FormatQuantity(57.0, Quantity::kAcceleration), "57.0 m/s²");
  EXPECT_EQ(FormatQuantity(1.93, Quantity::kRatio), "1.93");
  EXPECT_EQ(FormatQuantity(12.0, Quantity::kCount), "12");
  EXPECT_EQ(FormatQuantity(0.34, Quantity::kRate), "0.340/s");
  EXPECT_EQ(FormatQuantity(NAN, Quantity::kLength), "–");
  EXPECT_EQ(FormatQuantity(INFINITY, Quantity::kDuration), "–");
  EXPECT_EQ(FormatQuantity(0.0, Quantity::kLength), "0 m");
}

// Property: over random magnitudes the text, read back, is within half a unit of its third
// significant digit of the value (the unit from its suffix).
TEST(Charts, FormattedValuesReadBackToThreeSignificantDigits) {
  std::mt19937 rng(20261217);
  std::uniform_real_distribution<double> exponent(-7.0, 1.0), mantissa(1.0, 10.0);
  for (int i = 0; i < 2000; ++i) {
    const double v = (i % 2 ? -1.0 : 1.0) * mantissa(rng) * std::pow(10.0, std::floor(exponent(rng)));
    const std::string s = FormatQuantity(v, Quantity::kLength);
    const double scale = s.ends_with(" µm") ? 1e-6 : s.ends_with(" mm") ? 1e-3 : 1.0;
    const double back = std::stod(s) * scale;
    EXPECT_LE(std::abs(back - v), 0.005 * std::abs(v) + 1e-15) << v << " -> " << s;
  }
}

// The data file: every series decimated to the budget with its last point kept, non-finite points
// dropped, "</" never appearing (the text could not end a script element).
TEST(Charts, DataFileDecimatesAndDropsNonFinitePoints) {
  Chart c{"gap", "title </script>", "t [s]", "gap [mm]", {}, {}, {{NAN, "nan line", "#000"}}, false, 100, {}, {}};
  ChartSeries s{"s", {}, "#000", true, false, false, 1.0};
  for (int i = 0; i < 1001; ++i) s.xy.emplace_back(i, i == 500 ? INFINITY : i);
  c.series = {s};
  const std::string js = ChartDataScript({c});
  ASSERT_EQ(js.rfind("window.TROCAR_REPORT = ", 0), 0u);
  EXPECT_EQ(js.find("</"), std::string::npos);
  const std::string body = js.substr(23, js.size() - 23 - 2);
  const nlohmann::json j = nlohmann::json::parse(body);
  const auto& xy = j["charts"][0]["series"][0]["xy"];
  EXPECT_LE(xy.size(), 101u);
  EXPECT_GE(xy.size(), 50u);  // every k-th: k = ceil(n / budget)
  EXPECT_EQ(xy.back()[0].get<double>(), 1000.0);
  for (const auto& p : xy) EXPECT_TRUE(std::isfinite(p[1].get<double>()));
  EXPECT_TRUE(j["charts"][0]["lines"].empty());
  EXPECT_EQ(j["charts"][0]["title"].get<std::string>(), "title </script>");
}

}  // namespace
}  // namespace trocar::datasets
