#include "trocar/runtime/closed_loop.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <mutex>
#include <sstream>

#include "trocar/common/labels.hpp"
#include "trocar/common/status.hpp"

namespace trocar::runtime {

using control::TaskState;

cv::Mat OverlayFrame(const cv::Mat& left, const cv::Mat& labels_w, TaskState s, double t) {
  cv::Mat out = left.clone();
  cv::Mat labels;
  cv::resize(labels_w, labels, left.size(), 0, 0, cv::INTER_NEAREST);
  for (int r = 0; r < out.rows; ++r) {
    auto* px = out.ptr<cv::Vec3b>(r);
    const auto* l = labels.ptr<std::uint16_t>(r);
    for (int c = 0; c < out.cols; ++c) {
      if (l[c] >= kLabelFirstInstrument && l[c] < kLabelTissue) {
        px[c] = cv::Vec3b(static_cast<uchar>(px[c][0] / 2 + 127), static_cast<uchar>(px[c][1] / 2),
                          static_cast<uchar>(px[c][2] / 2));
      }
    }
  }
  char buf[96];
  std::snprintf(buf, sizeof buf, "t = %.2f s  %s", t, std::string(control::ToString(s)).c_str());
  cv::putText(out, buf, cv::Point(12, 28), cv::FONT_HERSHEY_SIMPLEX, 0.7, cv::Scalar(255, 255, 255), 2);
  return out;
}

double RunDuration(const LoopSettings& o, const datasets::TaskSpec& t) {
  const double full = o.start_delay_s + t.appro_s + t.push_s + t.hold_s + t.release_s + t.depart_s + o.slack_s;
  return o.max_duration_s >= 0.0 ? std::min(o.max_duration_s, full) : full;
}

void MeasureClearances(const CommandedTask& task, const FrameTruth* truth, const control::WorldSnapshot* world,
                       FrameRecord* rec) {
  const Capsule full{{task.trocar_W, rec->tip_W}, task.shaft_radius_m};
  const std::optional<Capsule> rod = ClipFromRcm(full, task.trocar_W, kCannulaM);
  rec->clearance_true = false;
  // Tissue: what the source measured, else the recorded surface, else the perceived map.
  if (truth != nullptr && truth->clearance_tissue_m) {
    rec->clearance_tissue_m = *truth->clearance_tissue_m;
    rec->clearance_true = true;
  } else if (rod && truth != nullptr && truth->has_tissue) {
    double best = INFINITY;
    for (const Vec3& p : truth->tissue_W) best = std::min(best, (ClosestPointOnSegment(rod->axis, p) - p).norm());
    rec->clearance_tissue_m = best - rod->radius_m;
    rec->clearance_true = true;
  } else if (rod && world != nullptr && world->scene) {
    if (const auto d = world->scene->DistanceToTissue(*rod, 0.25)) rec->clearance_tissue_m = d->distance_m;
  }
  // Instruments: the same order of preference.
  rec->other_tips_W.clear();
  if (truth != nullptr && truth->clearance_instruments_m) {
    rec->clearance_instruments_m = *truth->clearance_instruments_m;
    rec->other_tips_W = truth->other_tips_W;
  } else if (truth != nullptr && truth->has_instruments) {
    for (const Capsule& c : truth->others_W) {
      rec->clearance_instruments_m = std::min(rec->clearance_instruments_m, Distance(rod ? *rod : full, c).distance_m);
    }
    rec->other_tips_W = truth->other_tips_W;
  } else if (world != nullptr) {
    for (const auto& tr : world->instruments) {
      rec->clearance_instruments_m = std::min(rec->clearance_instruments_m, Distance(rod ? *rod : full, tr.capsule()).distance_m);
      rec->other_tips_W.push_back(tr.tip_W);
    }
  }
}

ClosedLoop::ClosedLoop(CommandedTask task, const control::WorldModelParams& front_end,
                       const control::TaskControllerParams& tp, FrameSource* source, control::ArmPort* arm,
                       const LoopSettings& settings)
    : task_(std::move(task)), source_(source), arm_(arm), settings_(settings),
      world_(std::make_unique<control::WorldModel>(source->calibration(), source->T_W_C(), front_end)),
      mailbox_(&own_mailbox_),
      controller_(std::make_unique<control::TaskController>(tp, arm, mailbox_)),
      wall0_(std::chrono::steady_clock::now()) {}

ClosedLoop::ClosedLoop(CommandedTask task, const control::TaskControllerParams& tp, control::WorldMailbox* mailbox,
                       control::ArmPort* arm, const LoopSettings& settings)
    : task_(std::move(task)), arm_(arm), settings_(settings), mailbox_(mailbox),
      controller_(std::make_unique<control::TaskController>(tp, arm, mailbox_)),
      wall0_(std::chrono::steady_clock::now()) {}

ClosedLoop::~ClosedLoop() = default;

double ClosedLoop::duration_s() const {
  double d = RunDuration(settings_, task_.task);
  // A recording processed frame by frame is read to its end.
  if (source_ != nullptr && source_->lossless() && source_->size() && settings_.max_duration_s < 0.0) {
    d = std::max(d, static_cast<double>(*source_->size()) * source_->period_s());
  }
  return d;
}

void ClosedLoop::AddPlannerLoops(control::Scheduler* sched) {
  // On the wall clock the planner threads run SCHED_FIFO where allowed (the 200 Hz one highest) and
  // perception below them: a busy perception frame never delays the modulation.
  const bool wall = settings_.clock == control::ClockMode::kWall;
  control::TaskController* c = controller_.get();
  const double start = settings_.start_delay_s;
  sched->AddLoop("maps", 0.05, [c](double t) { c->StepMaps(t); }, {.realtime_priority = wall ? 10 : 0});
  sched->AddLoop("dtr", 0.01, [c, start](double t) {
    if (t >= start) c->Start();
    c->StepGlobal(t);
  }, {.realtime_priority = wall ? 20 : 0});
  sched->AddLoop("ds", 0.005, [c](double t) { c->StepLocal(t); }, {.realtime_priority = wall ? 30 : 0});
  sched->AddLoop("arm", 0.05, [c](double t) { c->StepArm(t); }, {.realtime_priority = wall ? 25 : 0});
}

void ClosedLoop::Perceive(const SourceFrame& f, const LoopHooks& hooks, ClosedLoopResult* res) {
  FrameRecord rec;
  rec.t_s = f.t_s;
  rec.index = f.frame.index;
  rec.state = controller_->state();
  if (f.commanded_tip_W) {
    rec.tip_W = *f.commanded_tip_W;
  } else {
    control::CartesianState m;
    if (arm_->measured_cp(f.t_s, &m)) rec.tip_W = m.T_W_tip.translation();
  }
  std::shared_ptr<const control::WorldSnapshot> w;
  cv::Mat overlay;
  if (hooks.restore) {
    LoopHooks::Restored r = hooks.restore(f, &rec);
    if (r.world) {
      mailbox_->Publish(r.world);
      w = std::move(r.world);
      overlay = std::move(r.overlay);
    }
  }
  if (!w) {
    rec.perception = world_->Process(f.frame.left, f.frame.right, f.t_s,
                                     Capsule{{task_.trocar_W, rec.tip_W}, task_.shaft_radius_m}, mailbox_, f.known_W);
    w = mailbox_->Latest();
    if (settings_.keep_frame_every > 0 && f.frame.index % settings_.keep_frame_every == 0) {
      overlay = OverlayFrame(f.frame.left, world_->last_segmentation().labels, rec.state, f.t_s);
    }
    if (hooks.perceived) hooks.perceived(f, rec, *w, overlay);
  }
  if (!overlay.empty()) res->kept_frames.emplace_back(f.t_s, overlay);
  MeasureClearances(task_, &f.truth, w.get(), &rec);
  last_world_ = std::move(w);
  res->frames.push_back(std::move(rec));
}

ClosedLoopResult ClosedLoop::Run(const LoopHooks& hooks) {
  ClosedLoopResult res;
  res.name = task_.name;
  res.goal_W = task_.task.goal_W;
  res.approach_W = controller_->approach_W();
  res.push_W = controller_->push_W();
  res.safe_W = task_.task.safe_W;
  res.safety_margin_m = controller_->params().local.ds.safety_margin_m;
  const double duration = duration_s();
  const bool wall = settings_.clock == control::ClockMode::kWall;
  if (source_ != nullptr) res.frames.reserve(static_cast<std::size_t>(duration / source_->period_s()) + 2);
  if (wall && settings_.realtime_memory) res.realtime_memory = control::PrepareRealtimeMemory();
  control::Scheduler sched;

  // The camera's idea of the commanded tip: the arm's last measurement (a dead arm stays where it
  // was last seen).
  Vec3 camera_tip = task_.tip0_W;
  const auto measured_tip = [&](double t) {
    control::CartesianState m;
    if (arm_->measured_cp(t, &m)) camera_tip = m.T_W_tip.translation();
    return camera_tip;
  };
  std::vector<SourceFrame> batch;
  bool ended = false;
  // Released frames for the lossy path: the camera loop writes the newest, perception takes it.
  struct Released {
    long n = 0;
    SourceFrame f;
  };
  std::mutex released_mu;
  std::shared_ptr<const Released> released;
  long released_count = 0, perceived_n = -1;

  if (source_ != nullptr && source_->lossless()) {
    // Every recorded frame is perceived in the tick its stamp falls in: it never loses one. The
    // loop ticks at the frame rate, at least at the maps' 20 Hz.
    sched.AddLoop("perception", std::min(source_->period_s(), 0.05), [&](double t) {
      const Vec3 tip = measured_tip(t);
      batch.clear();
      if (!ended && !source_->Poll(t, tip, &batch)) ended = true;
      for (SourceFrame& f : batch) {
        Perceive(f, hooks, &res);
        held_truth_ = std::move(f.truth);
        if (hooks.progress) hooks.progress(t, duration);
      }
      if (!batch.empty() || !last_world_ || !source_->holds_last_view()) return;
      // Between frames and after the last one the scene is held as it was last seen (a recording
      // is the world it shows; the task goes on against its last view), republished so that the
      // planners' maps stay fresh.
      auto w = std::make_shared<control::WorldSnapshot>(*last_world_);
      w->stamp_s = t;
      w->version = last_world_->version + 1;
      last_world_ = w;
      mailbox_->Publish(w);
      FrameRecord rec;
      rec.t_s = t;
      rec.state = controller_->state();
      rec.tip_W = tip;
      rec.perceived = false;
      MeasureClearances(task_, &held_truth_, w.get(), &rec);
      res.frames.push_back(std::move(rec));
    }, {.source_driven = true});
  } else if (source_ != nullptr) {
    // The camera is its own loop (on the wall clock its own thread, as an endoscope is its own
    // device), niced below everything; perception takes its newest frame.
    sched.AddLoop("camera", source_->period_s(), [&](double t) {
      if (ended) return;
      batch.clear();
      if (!source_->Poll(t, measured_tip(t), &batch)) ended = true;  // the camera went dark
      if (batch.empty()) return;
      auto r = std::make_shared<Released>();
      r->f = std::move(batch.back());
      std::lock_guard<std::mutex> lock(released_mu);
      r->n = released_count++;
      released = std::move(r);
    }, {.nice = wall ? 5 : 0, .best_effort = true});
    int perception_loop = -1;
    perception_loop = sched.AddLoop("perception", source_->period_s(), [&](double t) {
      std::shared_ptr<const Released> r;
      {
        std::lock_guard<std::mutex> lock(released_mu);
        r = released;
      }
      if (!r || r->n == perceived_n) return;  // no new frame
      // Its deadline is the next frame: frames the camera delivered and perception never took.
      if (r->n > perceived_n + 1) sched.AddMisses(perception_loop, r->n - perceived_n - 1);
      perceived_n = r->n;
      Perceive(r->f, hooks, &res);
      if (hooks.progress) hooks.progress(t, duration);
    }, {.realtime_priority = wall ? 5 : 0, .source_driven = true});
    if (settings_.self_check_period_s > 0.0) {
      // The stereo self-check (every other run checks a frame the previous one asked for).
      sched.AddLoop("self-check", settings_.self_check_period_s, [this](double) { world_->RunSelfCheck(); },
                    {.nice = wall ? 10 : 0, .best_effort = true});
    }
  }
  AddPlannerLoops(&sched);
  // The state is compared as the enum: only a change calls on_state.
  std::optional<TaskState> last_state;
  if (hooks.on_state || hooks.status) {
    sched.AddLoop("status", 0.05, [&](double t) {
      if (hooks.status) hooks.status(t, *controller_);
      const TaskState s = controller_->state();
      if (s == last_state || !hooks.on_state) return;
      last_state = s;
      hooks.on_state(s);
    }, {.nice = wall ? 10 : 0, .best_effort = true});
  }
  sched.Run(settings_.clock, duration, [this] { return controller_->finished(); });
  if (hooks.on_state) hooks.on_state(controller_->state());
  if (hooks.finished) hooks.finished();
  Collect(sched, hooks, &res);
  return res;
}

void ClosedLoop::Collect(const control::Scheduler& sched, const LoopHooks& hooks, ClosedLoopResult* res) {
  const control::TaskController& controller = *controller_;
  res->loops = sched.stats();
  res->planned = controller.planned();
  res->executed = controller.executed();
  const control::TaskFsm& fsm = controller.fsm();
  for (std::size_t i = 0; i < fsm.num_logged(); ++i) res->transitions.push_back(fsm.transition(i));
  res->states_visited = fsm.visited();
  res->final_state = fsm.state();
  res->completed = fsm.completed();
  res->goal_error_m = -INFINITY;
  for (TaskState s : {TaskState::kAppro, TaskState::kPush, TaskState::kRelease, TaskState::kDepart}) {
    const double e = controller.phase_goal_error_m(s);
    if (std::isnan(e)) continue;
    res->phase_errors.emplace_back(std::string(control::ToString(s)), e);
    res->goal_error_m = std::max(res->goal_error_m, e);
  }
  if (res->phase_errors.empty()) res->goal_error_m = NAN;
  bool any_true = false, any_perceived = false;
  control::ContactEpisode episode;  // a retraction from contact (a safety state) still counts as contact
  for (const FrameRecord& f : res->frames) {
    res->min_clearance_instruments_m = std::min(res->min_clearance_instruments_m, f.clearance_instruments_m);
    double& c = episode.Update(f.state, f.clearance_tissue_m) ? res->min_clearance_tissue_contact_m
                                                              : res->min_clearance_tissue_free_m;
    c = std::min(c, f.clearance_tissue_m);
    (f.clearance_true ? any_true : any_perceived) = true;
  }
  res->clearance_reference = any_true && any_perceived ? "ground truth and perceived world"
                             : any_true                ? "ground truth"
                                                       : "perceived world";
  res->last_depth_map = controller.depth_map();
  controller.ControlPoints(&res->cps, &res->original_cps);
  if (hooks.final_map_bt) {
    res->tissue_map_bt = hooks.final_map_bt();
  } else if (world_) {
    std::ostringstream bt;
    world_->tissue_map().WriteBinary(bt);
    res->tissue_map_bt = bt.str();
  }
  res->wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0_).count();
}

}  // namespace trocar::runtime
