#pragma once

#include <filesystem>
#include <string>

#include "trocar/common/camera.hpp"

/// Stereo calibrations in OpenCV FileStorage form (YAML, XML or JSON, chosen by the extension), as
/// endoscope datasets ship them (SCARED's `endoscope_calibration.yaml`, the SCARED toolkit's JSON).
namespace trocar::datasets {

/// Reads `K1` (or `M1`), `D1`, `K2` (or `M2`), `D2`, `R`, `T` (3×1 or 1×3). Lengths are
/// millimetres, as SCARED and OpenCV's samples store them, unless the optional string key
/// `length_unit` says "m"; they are returned in metres. The image size is read from
/// `image_width`/`image_height` or from SCARED's `image_size` ([rows, cols]); when the file has
/// none, width and height are 0 and the caller takes them from the images. Every error is a
/// trocar::ConfigError naming the file and the key: missing key, wrong shape, a camera matrix that
/// is not one, an R that is not a rotation, a baseline outside [0.1 mm, 1 m].
StereoCalibration ReadStereoCalibration(const std::filesystem::path& path);

/// Writes the format read above (millimetres, `length_unit: mm`, the image size, and the given
/// RMS reprojection error when it is non-negative), atomically (temporary file, then rename).
void WriteStereoCalibration(const std::filesystem::path& path, const StereoCalibration& calib,
                            double rms_reprojection_px = -1.0);

}  // namespace trocar::datasets
