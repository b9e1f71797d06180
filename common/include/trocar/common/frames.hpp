#pragma once

/// \file
/// The frame letters used in names across trocar (DESIGN.md, "Frames, units, notation").
///
/// - `W` world: the robots' calibrated common base (paper §IV-A).
/// - `C` the left endoscope camera, OpenCV convention (x right, y down, z forward).
/// - `R` the RCM frame of an instrument: origin at the trocar point, z along the nominal insertion
///   axis pointing into the body, x the world x axis projected onto the plane normal to z (the
///   world y axis when z is parallel to world x), y = z × x. See trocar/common/rcm.hpp.
/// - `I` an instrument tip.
///
/// `T_A_B` is the pose of frame B in frame A (`p_A = T_A_B * p_B`); points carry their frame as a
/// suffix (`tip_W`, `points_C`).
namespace trocar::frames {

inline constexpr char kWorld = 'W';
inline constexpr char kCamera = 'C';
inline constexpr char kRcm = 'R';
inline constexpr char kTip = 'I';

}  // namespace trocar::frames
