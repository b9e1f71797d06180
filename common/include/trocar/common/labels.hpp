#pragma once

#include <cstdint>

/// Values of a label image (CV_16UC1) — perception's output and the synthetic scene's ground truth.
namespace trocar {

inline constexpr std::uint16_t kLabelUnknown = 0;          ///< No depth / nothing seen.
inline constexpr std::uint16_t kLabelFirstInstrument = 1;  ///< Instrument i has label 1 + i.
inline constexpr std::uint16_t kLabelTissue = 64;          ///< Tissue in no organ cluster.
inline constexpr std::uint16_t kLabelFirstOrgan = 65;      ///< Organ j has label 65 + j.

}  // namespace trocar
