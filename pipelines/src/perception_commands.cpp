// `trocar depth`, `trocar segment`, `trocar calibrate`: the perception jobs on stereo pairs.
// Thin: read inputs (datasets), run perception, write outputs all or nothing, print one JSON line.
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <nlohmann/json.hpp>

#include <cmath>
#include <filesystem>
#include <iostream>
#include <memory>
#include <utility>
#include <vector>

#include "commands.hpp"
#include "trocar/common/status.hpp"
#include "trocar/datasets/calibration_io.hpp"
#include "trocar/datasets/frame_io.hpp"
#include "trocar/datasets/image_io.hpp"
#include "trocar/perception/segmentation.hpp"
#include "trocar/perception/stereo_calibration.hpp"
#include "trocar/perception/stereo_depth.hpp"

namespace trocar::cli {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

struct StereoOptions {
  std::string left, right, calib, out, profile = "fast";
  int working_width = 640;
  double min_depth = 0.035, max_depth = 0.30;
};

/// The options shared by the stereo commands (each adds its own --left/--right).
void AddStereoOptions(CLI::App* cmd, StereoOptions* o) {
  cmd->add_option("--calib", o->calib, "Stereo calibration (OpenCV FileStorage YAML/XML/JSON)")->required();
  cmd->add_option("--working-width", o->working_width, "Matching resolution width [px] (0: full)")
      ->capture_default_str();
  cmd->add_option("--profile", o->profile, "Matcher profile: fast (real time) or accurate (LR + WLS)")
      ->check(CLI::IsMember({"fast", "accurate"}))->capture_default_str();
  cmd->add_option("--min-depth", o->min_depth, "Nearest depth searched [m]")->capture_default_str();
  cmd->add_option("--max-depth", o->max_depth, "Farthest depth searched [m]")->capture_default_str();
}

json Vec(const Vec3& v) { return json::array({v.x(), v.y(), v.z()}); }

/// The depth pipeline of one calibration over one or more pairs (tables built once, the
/// self-check running on its own period): reads each pair, checks its sizes, processes it.
class DepthRunner {
 public:
  explicit DepthRunner(const StereoOptions& o) : o_(o), calib_(datasets::ReadStereoCalibration(o.calib)) {}

  perception::DepthFrame Run(const std::string& left_path, const std::string& right_path) {
    const cv::Mat left = datasets::ReadColourImage(left_path), right = datasets::ReadColourImage(right_path);
    auto size = [](const cv::Mat& m) { return std::to_string(m.cols) + "x" + std::to_string(m.rows); };
    if (left.size() != right.size())
      throw ConfigError(left_path + " is " + size(left) + " but " + right_path + " is " + size(right));
    if (calib_.width == 0) {
      calib_.width = left.cols;
      calib_.height = left.rows;
    } else if (calib_.width != left.cols || calib_.height != left.rows) {
      throw ConfigError(left_path + " is " + size(left) + " but " + o_.calib + " is for " +
                       std::to_string(calib_.width) + "x" + std::to_string(calib_.height) + " images");
    }
    if (!depth_) {
      perception::StereoDepthParams p;
      p.rectifier.working_width_px = o_.working_width;
      p.min_depth_m = o_.min_depth;
      p.max_depth_m = o_.max_depth;
      if (o_.profile == "accurate") p.matcher = perception::StereoMatcherParams::Accurate();
      depth_ = std::make_unique<perception::StereoDepth>(calib_, p);
    }
    return depth_->Process(left, right);
  }

 private:
  StereoOptions o_;
  StereoCalibration calib_;
  std::unique_ptr<perception::StereoDepth> depth_;
};

json ThirdsJson(const perception::ResidualByThird& t) {
  const auto v = [](double x) { return std::isfinite(x) ? json(x) : json(nullptr); };
  return {{"columns_px", {v(t.columns[0]), v(t.columns[1]), v(t.columns[2])}},
          {"rows_px", {v(t.rows[0]), v(t.rows[1]), v(t.rows[2])}}};
}

json RectificationJson(const perception::SelfCheckReport& c) {
  json j = {{"residual_before_px", c.residual_before_px},
            {"residual_after_px", c.residual_after_px},
            {"thirds_before", ThirdsJson(c.thirds_before)},
            {"thirds_after", ThirdsJson(c.thirds_after)},
            {"corrected", c.corrected},
            {"recalibrated", c.recalibrated},
            {"matches", c.matches},
            {"valid", c.valid}};
  if (c.recalibrated)
    j["refinement"] = {{"rounds", c.refinement_rounds},
                       {"inliers", c.refinement.inliers},
                       {"rotation_change_deg", c.refinement.rotation_change_deg},
                       {"baseline_direction_estimated", c.refinement.baseline_direction_estimated},
                       {"baseline_direction_change_deg", c.refinement.baseline_direction_change_deg},
                       {"median_epipolar_before_px", c.refinement.median_epipolar_before_px},
                       {"median_epipolar_after_px", c.refinement.median_epipolar_after_px}};
  return j;
}

json DepthJson(const perception::DepthFrame& f) {
  const int known = cv::countNonZero(f.depth_m == f.depth_m);
  return {{"width", f.depth_m.cols},
          {"height", f.depth_m.rows},
          {"valid_fraction", double(known) / double(f.depth_m.total())},
          {"timings_ms", {{"rectify", f.timings.rectify_ms}, {"self_check", f.timings.check_ms},
                          {"match", f.timings.match_ms}, {"confidence", f.timings.confidence_ms},
                          {"depth", f.timings.depth_ms}, {"total", f.timings.total_ms}}},
          {"rectification", RectificationJson(f.check)}};
}

json CameraJson(const CameraIntrinsics& c) {
  json K = json::array();
  for (int r = 0; r < 3; ++r) K.push_back(json::array({c.K(r, 0), c.K(r, 1), c.K(r, 2)}));
  return {{"K", K}, {"distortion", c.distortion}};
}

fs::path Sibling(const fs::path& p, const std::string& ext) {
  fs::path s = p;
  return s.replace_extension(ext);
}

// An output that is one of the inputs is refused before anything runs (depth --out X.tiff wrote
// its preview over the left image X.png and its sidecar over the calibration X.json).
void RefuseOverwritingInputs(const std::vector<fs::path>& outputs, const StereoOptions& o) {
  cli::RefuseOverwritingInputs(outputs, {{o.left, "--left"}, {o.right, "--right"}, {o.calib, "--calib"}});
}

void WriteFloatTiffMat(const fs::path& path, const cv::Mat& m) {
  datasets::WriteFloatTiff(path, m.rows, m.cols, std::span<const float>(m.ptr<float>(0), m.total()));
}

void WriteText(const fs::path& path, const std::string& text) { datasets::WriteFileChecked(path, text + "\n"); }

/// A colour overlay of the labels: instruments in green, organs in distinct hues.
cv::Mat LabelPreview(const cv::Mat& labels, const cv::Mat& colour) {
  cv::Mat out = colour.clone();
  for (int v = 0; v < labels.rows; ++v)
    for (int u = 0; u < labels.cols; ++u) {
      const int l = labels.at<std::uint16_t>(v, u);
      cv::Vec3b tint;
      if (l == perception::kLabelUnknown) continue;
      if (l < perception::kLabelTissue) tint = cv::Vec3b(0, 255, 0);
      else if (l == perception::kLabelTissue) continue;
      else {
        const int k = l - perception::kLabelFirstOrgan;
        tint = cv::Vec3b(static_cast<unsigned char>(80 * (k % 3) + 60), static_cast<unsigned char>(40 * (k % 5)),
                         static_cast<unsigned char>(255 - 60 * (k % 4)));
      }
      auto& px = out.at<cv::Vec3b>(v, u);
      for (int c = 0; c < 3; ++c) px[c] = static_cast<unsigned char>((px[c] + tint[c]) / 2);
    }
  return out;
}

/// Depth and segmentation of one pair; writes its outputs and prints its JSON line.
void SegmentFrame(const StereoOptions& frame, const fs::path& out, DepthRunner* runner,
                  perception::RcmTracker* tracker, datasets::StagedFiles* outputs);

}  // namespace

Action AddDepthCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand("depth", "Stereo depth of one pair in the unrectified left camera frame");
  auto o = std::make_shared<StereoOptions>();
  cmd->add_option("--left", o->left, "Left image (unrectified)")->required();
  cmd->add_option("--right", o->right, "Right image (unrectified)")->required();
  AddStereoOptions(cmd, o.get());
  cmd->add_option("--out", o->out,
                  "Depth TIFF (metres, NaN unknown); writes also .confidence.tiff (0-1), .ply, .png, .json")
      ->required()
      ->check(OutputFile());
  return [o] {
    const fs::path out(o->out);
    if (out.extension() != ".tiff" && out.extension() != ".tif")
      throw ConfigError(o->out + ": the output must be a .tiff or .tif file");
    RefuseOverwritingInputs(
        {out, Sibling(out, ".confidence.tiff"), Sibling(out, ".ply"), Sibling(out, ".png"), Sibling(out, ".json")}, *o);
    DepthRunner runner(*o);
    const perception::DepthFrame f = runner.Run(o->left, o->right);
    json line = DepthJson(f);
    const json sidecar = {{"what", "depth, metres, z in the unrectified left camera frame C; NaN unknown"},
                          {"camera", CameraJson(f.camera)}, {"left", o->left}, {"right", o->right},
                          {"calibration", o->calib}, {"profile", o->profile}, {"trocar", kVersionString},
                          {"frame", line}};
    datasets::WriteAllOrNothing({
        {out, [&](const fs::path& t) { WriteFloatTiffMat(t, f.depth_m); }},
        {Sibling(out, ".confidence.tiff"), [&](const fs::path& t) { WriteFloatTiffMat(t, f.confidence); }},
        {Sibling(out, ".ply"), [&](const fs::path& t) { datasets::WritePly(t, f.points_C, f.colour); }},
        {Sibling(out, ".png"), [&](const fs::path& t) {
           datasets::WriteColourPng(t, f.depth_m.rows, f.depth_m.cols,
                                    std::span<const float>(f.depth_m.ptr<float>(0), f.depth_m.total()),
                                    static_cast<float>(o->min_depth), static_cast<float>(o->max_depth));
         }},
        {Sibling(out, ".json"), [&](const fs::path& t) { WriteText(t, sidecar.dump(2)); }},
    });
    std::cout << line.dump() << std::endl;
    return kExitOk;
  };
}

Action AddSegmentCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "segment", "Depth, then instruments (capsules) and organs (labels) of one pair or a sequence of pairs");
  auto o = std::make_shared<StereoOptions>();
  auto lefts = std::make_shared<std::vector<std::string>>();
  auto rights = std::make_shared<std::vector<std::string>>();
  cmd->add_option("--left", *lefts, "Left image(s), unrectified, in time order")->required();
  cmd->add_option("--right", *rights, "Right image(s), as many as --left")->required();
  AddStereoOptions(cmd, o.get());
  cmd->add_option("--out", o->out,
                  "Label image (16-bit PNG; with several pairs NAME_000000.png, ...); writes also .preview.png, "
                  ".ply, .json")
      ->required()
      ->check(OutputFile());
  return [o, lefts, rights] {
    const fs::path out(o->out);
    if (out.extension() != ".png") throw ConfigError(o->out + ": the output must be a .png file");
    if (lefts->size() != rights->size())
      throw ConfigError("--left has " + std::to_string(lefts->size()) + " images but --right has " +
                       std::to_string(rights->size()));
    perception::RcmTracker tracker;
    DepthRunner runner(*o);
    datasets::StagedFiles outputs;  // every pair's files, renamed into place only when all succeeded
    for (std::size_t i = 0; i < lefts->size(); ++i) {
      StereoOptions frame = *o;
      frame.left = (*lefts)[i];
      frame.right = (*rights)[i];
      fs::path frame_out = out;
      if (lefts->size() > 1) {
        char suffix[32];
        std::snprintf(suffix, sizeof suffix, "_%06zu", i);
        frame_out.replace_filename(out.stem().string() + suffix + ".png");
      }
      SegmentFrame(frame, frame_out, &runner, &tracker, &outputs);
    }
    outputs.Commit();
    json rcm = json::array();
    for (const auto& t : tracker.tracks())
      rcm.push_back({{"track", t.id}, {"frames", t.points.size()}, {"valid", t.rcm.valid},
                     {"rcm_C", Vec(t.rcm.point)}, {"rms_distance_m", t.rcm.rms_distance_m}});
    std::cout << json{{"rcm_estimates", rcm}}.dump() << std::endl;
    return kExitOk;
  };
}

namespace {

void SegmentFrame(const StereoOptions& frame, const fs::path& out, DepthRunner* runner,
                  perception::RcmTracker* tracker, datasets::StagedFiles* outputs) {
  const StereoOptions* o = &frame;  // the frame's own inputs
  RefuseOverwritingInputs({out, fs::path(out).replace_extension(".preview.png"), Sibling(out, ".ply"), Sibling(out, ".json")},
                          frame);
  const perception::DepthFrame f = runner->Run(o->left, o->right);
  perception::SegmentationResult s = perception::Segmenter().Segment(f.points_C, f.colour);
  const std::vector<int> tracks = tracker->Add(&s.instruments);
  json tools = json::array();
  for (std::size_t k = 0; k < s.instruments.size(); ++k) {
    const auto& d = s.instruments[k];
    tools.push_back({{"label", perception::kLabelFirstInstrument + k}, {"track", tracks[k]}, {"radius_m", d.radius_m},
                     {"tip_C", Vec(d.tip_C)}, {"base_C", Vec(d.base_C)}, {"axis_dir_C", Vec(d.axis_dir_C)},
                     {"pixels", d.pixels}, {"inliers", d.inliers}});
  }
  json line = DepthJson(f);
  line["instruments"] = tools;
  line["organs"] = s.organs;
  line["timings_ms"]["segment"] = {{"colour", s.timings.colour_ms}, {"fit", s.timings.fit_ms},
                                   {"label", s.timings.label_ms}, {"organs", s.timings.organs_ms},
                                   {"total", s.timings.total_ms}};
  const json sidecar = {{"labels", {{"unknown", perception::kLabelUnknown},
                                    {"instrument_first", perception::kLabelFirstInstrument},
                                    {"tissue", perception::kLabelTissue},
                                    {"organ_first", perception::kLabelFirstOrgan}}},
                        {"camera", CameraJson(f.camera)}, {"frame", line}, {"trocar", kVersionString}};
  fs::path preview = out;
  preview.replace_extension(".preview.png");
  outputs->Add(out, [&](const fs::path& t) { datasets::WriteImage(t, s.labels); });
  outputs->Add(preview, [&](const fs::path& t) { datasets::WriteImage(t, LabelPreview(s.labels, f.colour)); });
  outputs->Add(Sibling(out, ".ply"), [&](const fs::path& t) { datasets::WritePly(t, f.points_C, f.colour, s.labels); });
  outputs->Add(Sibling(out, ".json"), [&](const fs::path& t) { WriteText(t, sidecar.dump(2)); });
  line["left"] = o->left;
  std::cout << line.dump() << std::endl;
}

struct CalibrateOptions {
  std::string list, out;
  int board_cols = 9, board_rows = 6;
  double square_m = 0.025;
};

/// Image pairs from an OpenCV image list (`<imagelist>` of left, right, left, right, ...;
/// paths relative to the list).
std::vector<std::pair<fs::path, fs::path>> ReadImageList(const fs::path& list) {
  if (!fs::is_regular_file(list)) throw ConfigError(list.string() + ": image list not found");
  cv::FileStorage fsr;
  try {
    fsr.open(list.string(), cv::FileStorage::READ);
  } catch (const cv::Exception& e) {
    throw ConfigError(list.string() + ": not an OpenCV FileStorage image list: " + e.err);
  }
  const cv::FileNode n = fsr["imagelist"];
  if (n.empty() || !(n.isSeq() || n.isString()))
    throw ConfigError(list.string() + ": imagelist: missing or not a sequence of file names");
  std::vector<std::string> names;
  if (n.isString()) names.push_back(n.string());
  else
    for (const auto& it : n) names.push_back(static_cast<std::string>(it));
  if (names.size() % 2 != 0 || names.empty())
    throw ConfigError(list.string() + ": imagelist: expected left/right pairs, got " + std::to_string(names.size()) + " names");
  std::vector<std::pair<fs::path, fs::path>> pairs;
  for (std::size_t i = 0; i < names.size(); i += 2)
    pairs.emplace_back(list.parent_path() / names[i], list.parent_path() / names[i + 1]);
  return pairs;
}

}  // namespace

Action AddCalibrateCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand("calibrate", "Stereo calibration from chessboard pairs (OpenCV)");
  auto o = std::make_shared<CalibrateOptions>();
  cmd->add_option("--list", o->list, "OpenCV image list (left, right, left, right, ...)")->required();
  cmd->add_option("--board-cols", o->board_cols, "Inner corners per row")->capture_default_str();
  cmd->add_option("--board-rows", o->board_rows, "Inner corners per column")->capture_default_str();
  cmd->add_option("--square", o->square_m, "Chessboard square side [m]")->capture_default_str();
  cmd->add_option("--out", o->out, "Calibration to write (.yaml, .xml or .json)")->required()->check(OutputFile());
  return [o] {
    std::vector<std::pair<cv::Mat, cv::Mat>> views;
    const auto files = ReadImageList(o->list);
    std::vector<std::pair<std::string, std::string>> inputs = {{o->list, "--list"}};
    for (const auto& [lf, rf] : files) inputs.insert(inputs.end(), {{lf.string(), "--list"}, {rf.string(), "--list"}});
    RefuseOverwritingInputs({fs::path(o->out)}, inputs);
    for (const auto& [lf, rf] : files) views.emplace_back(datasets::ReadColourImage(lf), datasets::ReadColourImage(rf));
    // Its ConfigError names the pair ("pair 3: image size differs ..."): pairs are counted in the list's order.
    const perception::StereoCalibrationResult r =
        perception::CalibrateStereo(views, {o->board_cols, o->board_rows, o->square_m});
    datasets::WriteStereoCalibration(o->out, r.calibration, r.rms_px);
    json skipped = json::array();
    for (std::size_t i : r.skipped) skipped.push_back(files[i].first.filename().string());
    std::cout << json{{"pairs_used", r.used.size()}, {"pairs_skipped", skipped}, {"rms_px", r.rms_px},
                      {"rms_left_px", r.rms_left_px}, {"rms_right_px", r.rms_right_px},
                      {"baseline_m", r.calibration.baseline_m()}, {"out", o->out}}.dump()
              << std::endl;
    return kExitOk;
  };
}

}  // namespace trocar::cli
