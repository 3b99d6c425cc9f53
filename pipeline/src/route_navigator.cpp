// RouteNavigator: see pipeline/route_navigator.hpp.
#include "pipeline/route_navigator.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <numbers>

#include "map_store/records.hpp"
#include "rt/clock.hpp"

namespace pipeline {
namespace {

const char* mode_name(NavigatorStatus::Mode m) {
  switch (m) {
    case NavigatorStatus::Idle: return "idle";
    case NavigatorStatus::Teach: return "teach";
    case NavigatorStatus::Repeat: return "repeat";
    case NavigatorStatus::Blocked: return "blocked";
  }
  return "?";
}

void refuse(ModeReply& reply, const char* fmt, ...) __attribute__((format(printf, 2, 3)));
void refuse(ModeReply& reply, const char* fmt, ...) {
  reply.ok = false;
  va_list args;
  va_start(args, fmt);
  std::vsnprintf(reply.reason, sizeof reply.reason, fmt, args);
  va_end(args);
}

// Still, for the no-progress supervision: the odometry within these of
// where the spell began. Not tighter: the demo's repeat to home (the 14:35
// run) stood servoing for 190 s at building_loop's (1.7, 6.1), the base
// dithering at up to 3 cm/s either way, within 2.5 cm and 0.25 degrees of
// turret, and a 1 cm bound was crossed often enough to restart the count.
// The final phase's creep (6 mm/s, 0.23 degrees/s) leaves these in under
// 9 s.
constexpr double kStillM = 0.05;
constexpr double kStillRad = 1.0 * std::numbers::pi / 180.0;

}  // namespace

rt::Result<std::unique_ptr<RouteNavigator>> RouteNavigator::open(const RouteNavigatorConfig& config,
                                                                 std::string& recovery) {
  mapstore::Map map;
  std::string torn;
  MapJournalConfig journal_config = config.journal;
  journal_config.defer_decoding = true;  // the worker decodes, first thing
  auto journal = MapJournal::open(config.map_file, map, torn, journal_config);
  if (!journal) return rt::make_error("map '" + config.map_file + "': " + journal.error().message);
  recovery = torn;
  // A teach session stopped while recording ends with an End key scene; one
  // without was cut short (a crash, a kill, power) and ends at its last
  // durable key scene, where the file now ends. A session stopped while
  // following a taught sequence records no End either: the message says so.
  if (!map.key_scenes.empty() && map.key_scenes.back().reason != mapstore::Reason::End) {
    const mapstore::KeyScene& k = map.key_scenes.back();
    if (!recovery.empty()) recovery += "; ";
    recovery += "the last teach session has no end of its own (interrupted, or stopped on a taught sequence): "
                "it ends at key scene " + std::to_string(k.id) + " (sequence " + std::to_string(k.sequence) + ")";
  }
  return std::unique_ptr<RouteNavigator>(new RouteNavigator(config, std::move(*journal), std::move(map), recovery));
}

RouteNavigator::RouteNavigator(const RouteNavigatorConfig& config, std::unique_ptr<MapJournal> journal,
                               mapstore::Map map, const std::string& recovery)
    : config_(config), map_(std::move(map)), journal_(std::move(journal)), sink_(*journal_) {
  std::snprintf(recovery_, sizeof recovery_, "%s", recovery.c_str());
  durable_floor_ = static_cast<uint32_t>(map_.key_scenes.size());
  for (const mapstore::Place& p : map_.places)
    if (p.name.rfind("place-", 0) == 0) marked_ = std::max(marked_, std::atoi(p.name.c_str() + 6));
  // A `where`'s view is copied into buffers of the camera's size, made here.
  job_.grey.create(config_.camera.height, config_.camera.width, CV_8UC1);
  job_.bgr.create(config_.camera.height, config_.camera.width, CV_8UC3);
  worker_ = std::thread([this] { work(); });
}

RouteNavigator::~RouteNavigator() {
  for (int s = job_state_.load(std::memory_order_acquire); s == Queued || s == Decoding || s == DecodingQueued;
       s = job_state_.load(std::memory_order_acquire))
    job_state_.wait(s, std::memory_order_acquire);
  job_state_.store(Quit, std::memory_order_release);
  job_state_.notify_all();
  worker_.join();
  (void)close();
}

void RouteNavigator::work() {
  const std::size_t key_scenes = map_.key_scenes.size();
  const std::string e = mapstore::decode_deferred(map_, [&](std::size_t done) {
    decoded_.store(static_cast<uint32_t>(done), std::memory_order_relaxed);
    if (config_.decoded) config_.decoded(done, key_scenes);
  });
  if (!e.empty()) std::snprintf(decode_error_, sizeof decode_error_, "%s", e.c_str());
  // The loop may withdraw a queued request (DecodingQueued -> Decoding)
  // while this runs: only the state seen here is acted on.
  for (int was = job_state_.load(std::memory_order_acquire);
       !job_state_.compare_exchange_weak(was, was == DecodingQueued ? Queued : Free, std::memory_order_acq_rel);) {
  }
  job_state_.notify_all();
  for (;;) {
    int s = job_state_.load(std::memory_order_acquire);
    while (s != Queued && s != Quit) {
      job_state_.wait(s, std::memory_order_acquire);
      s = job_state_.load(std::memory_order_acquire);
    }
    if (s == Quit) break;
    run(job_);
    job_state_.store(Done, std::memory_order_release);
    job_state_.notify_all();
  }
  job_.retired_teacher.reset();
  job_.retired_repeater.reset();
}

void RouteNavigator::run(Job& job) {
  job.retired_teacher.reset();
  job.retired_repeater.reset();
  job.refused[0] = '\0';
  job.upgraded_ms = 0.0;
  if (decode_error_[0] && job.kind != Job::None) {
    static constexpr const char* kWhat[] = {"", "teach start", "repeat", "where"};
    job.proposal = 0;
    std::snprintf(job.refused, sizeof job.refused, "%s: refused: the map is damaged (%.96s); `navmap check` it",
                  kWhat[job.kind], decode_error_);
    return;
  }
  switch (job.kind) {
    case Job::None: return;
    case Job::Teach: {
      // A map of an older format is rewritten here, before the robot may
      // move and before the first record: on a kilometre's map that takes
      // seconds, which the journal's first batch would otherwise wait for.
      const int64_t t0 = rt::now_ns();
      const uint32_t was = journal_->version();
      if (const rt::Status s = journal_->prepare(); !s) {
        // The whole message (paths and all) is in navd's log; the reply says why in a line.
        std::snprintf(job.refused, sizeof job.refused,
                      "teach start: refused: the version-%u map cannot be upgraded to version %u (it is left as it "
                      "was): %s",
                      was, mapstore::kFormatVersion,
                      s.error().code != 0 ? std::strerror(s.error().code) : s.error().message.c_str());
        return;
      }
      job.version = journal_->version();
      job.upgraded_ms = was == job.version ? 0 : static_cast<double>(rt::now_ns() - t0) / rt::kNsPerMs;
      job.teacher = std::make_unique<Teacher>(map_, &sink_, config_.camera, config_.teacher);
      return;
    }
    case Job::Repeat: {
      auto repeater = std::make_unique<Repeater>(map_, config_.camera, config_.repeat);
      const std::string refused = repeater->start(job.current, job.goal);
      if (!refused.empty()) std::snprintf(job.refused, sizeof job.refused, "repeat: refused: %s", refused.c_str());
      else job.repeater = std::move(repeater);
      return;
    }
    case Job::Locate: {
      // Teaching and junctions change the map between `where`s.
      if (!relocaliser_ || relocaliser_key_scenes_ != map_.key_scenes.size() ||
          relocaliser_locations_ != map_.locations.size()) {
        relocaliser_ = std::make_unique<Relocaliser>(map_, config_.camera, config_.relocaliser);
        relocaliser_key_scenes_ = map_.key_scenes.size();
        relocaliser_locations_ = map_.locations.size();
      }
      const Relocalisation r = relocaliser_->locate(job.grey, job.bgr);
      job.proposal = r.key_scene ? *r.key_scene : 0;
      if (!job.proposal) {
        std::snprintf(job.refused, sizeof job.refused,
                      "where: no key scene of the map matches this view; drive to a taught place and ask again");
        return;
      }
      job.score = r.score;
      const double nan = std::numeric_limits<double>::quiet_NaN();
      job.right_m = r.offset && r.offset->right_m ? *r.offset->right_m : nan;
      job.forward_m = r.offset && r.offset->forward_m ? *r.offset->forward_m : nan;
      job.yaw_rad = r.offset ? r.offset->yaw_rad : nan;
      return;
    }
  }
}

void RouteNavigator::queue(Job::Kind kind, const ModeRequest& q, ModeReply& reply) {
  job_.kind = kind;
  job_.ticket = q.ticket;
  job_.deadline_ns = q.deadline_ns;
  job_cancelled_ = false;
  int was = Decoding;
  if (!job_state_.compare_exchange_strong(was, DecodingQueued, std::memory_order_acq_rel))
    job_state_.store(Queued, std::memory_order_release);
  job_state_.notify_one();
  reply.pending = true;
}

bool RouteNavigator::poll(ModeReply& reply, int64_t now_ns) {
  int s = job_state_.load(std::memory_order_acquire);
  // A request still waiting for the map's decoding is withdrawn when its
  // asker stops waiting (or STOP came): answered now, with how far the
  // decoding has come, rather than worked out after the asker gave up.
  if (s == DecodingQueued && (job_cancelled_ || (job_.deadline_ns != 0 && now_ns > job_.deadline_ns)) &&
      job_state_.compare_exchange_strong(s, Decoding, std::memory_order_acq_rel)) {
    static constexpr const char* kWhat[] = {"", "teach start", "repeat", "where"};
    reply = ModeReply{};
    reply.ticket = job_.ticket;
    const Job::Kind kind = job_.kind;
    job_.kind = Job::None;
    if (job_cancelled_) {
      refuse(reply, "%s: refused: stopped before it was ready", kWhat[kind]);
    } else {
      const uint32_t done = decoded_.load(std::memory_order_relaxed);
      const std::size_t of = map_.key_scenes.size();
      refuse(reply,
             "%s: refused: the map is still loading (%u of %zu key scenes decoded, %.0f%%); nothing changed; ask "
             "again when `status` no longer shows map_loading",
             kWhat[kind], done, of, of ? 100.0 * done / of : 100.0);
    }
    return true;
  }
  if (s != Done) return false;
  apply(job_, reply, now_ns);
  job_state_.store(Free, std::memory_order_release);
  return true;
}

void RouteNavigator::apply(Job& job, ModeReply& reply, int64_t now_ns) {
  static constexpr const char* kWhat[] = {"", "teach start", "repeat", "where"};
  reply = ModeReply{};
  reply.ticket = job.ticket;
  reply.ok = true;
  const Job::Kind kind = job.kind;
  job.kind = Job::None;
  const bool late = job.deadline_ns != 0 && now_ns > job.deadline_ns;
  if (job_cancelled_ || late) {
    job.retired_teacher = std::move(job.teacher);
    job.retired_repeater = std::move(job.repeater);
    if (kind == Job::Locate) where_proposal_ = 0;
    if (kind == Job::Teach && job.upgraded_ms > 0)
      return refuse(reply, "teach start: refused: %s, but the map is now format %u (upgraded in %.0f ms); ask again",
                    job_cancelled_ ? "stopped before it was ready" : "that took longer than the asker waits",
                    job.version, job.upgraded_ms);
    return refuse(reply, "%s: refused: %s", kWhat[kind],
                  job_cancelled_ ? "stopped before it was ready"
                                 : "working it out took longer than the asker waits; nothing changed");
  }
  switch (kind) {
    case Job::None: return;
    case Job::Teach:
      if (job.refused[0]) return refuse(reply, "%s", job.refused);
      teacher_ = std::move(job.teacher);
      mode_ = NavigatorStatus::Teach;
      if (job.upgraded_ms > 0)
        note("idle -> teach: operator; map upgraded to format %u first (%.0f ms, the old file kept beside it); new "
             "sequence after %zu key scenes",
             job.version, job.upgraded_ms, map_.key_scenes.size());
      else
        note("idle -> teach: operator; new sequence after %zu key scenes", map_.key_scenes.size());
      return;
    case Job::Repeat:
      if (job.refused[0]) return refuse(reply, "%s", job.refused);
      job.retired_repeater = std::move(repeater_);
      repeater_ = std::move(job.repeater);
      std::snprintf(goal_, sizeof goal_, "%s", job.goal);
      where_proposal_ = 0;
      progress_ = Progress{};
      mode_ = NavigatorStatus::Repeat;
      note("idle -> repeat: to '%s' from key scene %u", goal_, job.current);
      return;
    case Job::Locate:
      where_proposal_ = job.proposal;
      if (job.refused[0]) return refuse(reply, "%s", job.refused);
      where_score_ = job.score;
      reply.key_scene = job.proposal;
      reply.score = job.score;
      reply.right_m = job.right_m;
      reply.forward_m = job.forward_m;
      reply.yaw_rad = job.yaw_rad;
      note("idle: where: key scene %u proposed (score %.2f); `junction accept` confirms it", where_proposal_,
           job.score);
      return;
  }
}

rt::Status RouteNavigator::close() {
  if (!journal_) return rt::Ok{};
  rt::Status st = journal_->close();
  return st;
}

void RouteNavigator::note(const char* fmt, ...) {
  va_list args;
  va_start(args, fmt);
  std::vsnprintf(note_, sizeof note_, fmt, args);
  va_end(args);
  ++transitions_;
}

uint32_t RouteNavigator::durable_key_scenes() const {
  const uint64_t durable = journal_->durable();
  uint32_t n = durable_floor_;
  for (std::size_t i = 0; i < pending_n_; ++i)
    if (pending_[i].first <= durable) n = std::max(n, pending_[i].second);
  return n;
}

void RouteNavigator::after_teach_step(const TeachStep& step) {
  markers_ = step.scene ? static_cast<int>(step.scene->markers.size()) : 0;
  servoable_ = step.servoable;
  // Said once a run: from here on recording may allocate in this loop.
  if (step.past_reserve_began && teacher_)
    note("teaching: a key scene or new marker needed more storage than was reserved for this run (teach.reserve_* "
         "for %zu key scenes): recording now allocates in the tracking loop",
         teacher_->config().teach.reserve_key_scenes);
  // Following a taught sequence records nothing: where the robot is comes
  // from the builder, not from the last key scene recorded.
  if (teacher_ && teacher_->builder().viewing() != 0) current_key_scene_ = teacher_->builder().viewing();
  if (step.recorded.empty()) return;
  // Forget what is already durable, then remember this edit's ticket.
  const uint32_t now_durable = durable_key_scenes();
  std::size_t kept = 0;
  for (std::size_t i = 0; i < pending_n_; ++i)
    if (pending_[i].second > now_durable) pending_[kept++] = pending_[i];
  pending_n_ = kept;
  durable_floor_ = now_durable;
  if (pending_n_ < pending_.size())
    pending_[pending_n_++] = {sink_.last_ticket(), static_cast<uint32_t>(map_.key_scenes.size())};
}

NavigatorOutput RouteNavigator::on_frame(const cv::Mat& frame, uint64_t frame_seq, const MarkerPredictions& prediction,
                                         const OdometrySample& odometry, int64_t now_ns) {
  NavigatorOutput out;
  out.command.hold = true;  // teaching: teleop drives; idle: nothing does
  out.command.frame_seq = frame_seq;
  out.points.frame_seq = frame_seq;
  frame_seq_ = frame_seq;
  // The last frame is kept (in buffers reused frame to frame) for `where`
  // and handed to the stage that runs.
  if (frame.channels() == 3) {
    cv::cvtColor(frame, grey_, cv::COLOR_BGR2GRAY);
    frame.copyTo(bgr_);
  } else {
    frame.copyTo(grey_);
    bgr_.release();
  }
  const double t_s = static_cast<double>(now_ns) / rt::kNsPerSec;
  if (mode_ == NavigatorStatus::Teach && teacher_) {
    TeachFrame tf;
    tf.seq = frame_seq;
    tf.stamp_s = t_s;
    tf.pose = {odometry.x_m, odometry.y_m, odometry.steer_rad, odometry.turret_rad};
    const TeachStep& step = teacher_->step(grey_, bgr_, tf);
    out.points = step.points;
    out.points.frame_seq = frame_seq;
    after_teach_step(step);
  } else if ((mode_ == NavigatorStatus::Repeat || mode_ == NavigatorStatus::Blocked) && repeater_) {
    const RepeatOutput r = repeater_->step(grey_, frame_seq, odometry, t_s, &prediction);
    out.command = r.command;
    out.command.frame_seq = frame_seq;
    after_repeat_step(repeater_->status());
    if (no_progress(repeater_->status(), odometry, t_s)) {
      out.command = VelocityCommand{};
      out.command.frame_seq = frame_seq;
    }
    if (mode_ == NavigatorStatus::Repeat || mode_ == NavigatorStatus::Blocked) {
      fill_predictor_input(out.predictor_input);
      out.predictor_input.frame_seq = frame_seq;
    }
  }
  prediction_ = prediction;
  return out;
}

void RouteNavigator::fill_predictor_input(PredictorInput& in) const {
  // The Repeater says which key scene it searches in and what it tracks, so
  // that the predictions coming back name the markers it seeks.
  repeater_->predictor_input(in);
}

void RouteNavigator::after_repeat_step(const RepeatStatus& st) {
  markers_ = st.tracked;
  servoable_ = st.state == RepeatState::Repeating;
  if (st.key_scene) current_key_scene_ = st.key_scene;
  switch (st.state) {
    case RepeatState::Repeating:
      if (mode_ == NavigatorStatus::Blocked) note("blocked -> repeat: %s", st.reason);
      mode_ = NavigatorStatus::Repeat;
      break;
    case RepeatState::Blocked:
      if (mode_ == NavigatorStatus::Repeat) note("repeat -> blocked: %s", st.reason);
      mode_ = NavigatorStatus::Blocked;
      break;
    case RepeatState::Arrived:
      current_key_scene_ = st.goal;
      std::snprintf(place_, sizeof place_, "%s", goal_);
      // The warning before the counts: the note is cut at its buffer's end.
      note("repeat -> idle: arrived at '%s' (key scene %u, %.2f px)%s, %d handoffs, %d sets refused", goal_, st.goal,
           st.pixel_error, st.heading_only ? ", by turning only: the base may stand off the spot" : "", st.handoffs,
           st.sets_refused);
      mode_ = NavigatorStatus::Idle;
      break;
    case RepeatState::Failed:
    case RepeatState::Idle:
      note("repeat -> idle: %s (%d sets refused)", st.reason[0] ? st.reason : "stopped", st.sets_refused);
      mode_ = NavigatorStatus::Idle;
      break;
  }
}

bool RouteNavigator::no_progress(const RepeatStatus& st, const OdometrySample& odometry, double t_s) {
  Progress& p = progress_;
  const double dt = p.last_s >= 0 ? std::max(0.0, t_s - p.last_s) : 0.0;
  p.last_s = t_s;
  if (mode_ != NavigatorStatus::Repeat && mode_ != NavigatorStatus::Blocked) {
    p = Progress{};
    return false;
  }
  // By the odometry, not the command: a turret command dithering about zero
  // moves nothing either. Only the frames servoing count; a blocked
  // search's are the Repeater's to bound (max_blocked_s), and a flicker
  // between the two does not start the count again.
  const bool moved = std::hypot(odometry.x_m - p.x_m, odometry.y_m - p.y_m) > kStillM ||
                     std::abs(odometry.turret_rad - p.turret_rad) > kStillRad;
  if (p.still_s < 0 || moved || st.key_scene != p.key_scene || st.target != p.target || st.leg != p.leg) {
    p.key_scene = st.key_scene;
    p.target = st.target;
    p.leg = st.leg;
    p.x_m = odometry.x_m;
    p.y_m = odometry.y_m;
    p.turret_rad = odometry.turret_rad;
    p.still_s = 0.0;
    return false;
  }
  if (st.state != RepeatState::Repeating) return false;
  p.still_s += dt;
  if (p.still_s < config_.no_progress_s) return false;
  repeater_->stop();
  note("repeat -> idle: no progress: servoing, the robot still for %.0f s at key scene %u (to %u, %.2f px); stopped "
       "(repeat.no_progress_s)",
       p.still_s, st.key_scene, st.target, st.pixel_error);
  mode_ = NavigatorStatus::Idle;
  servoable_ = false;
  markers_ = 0;
  p = Progress{};
  return true;
}

void RouteNavigator::end_teach(const char* why) {
  if (!teacher_) return;
  after_teach_step(teacher_->stop());
  note("teach -> idle: %s; the map has %zu key scenes", why, map_.key_scenes.size());
  job_.retired_teacher = std::move(teacher_);  // a Teach job always ran since the last one retired
  mode_ = NavigatorStatus::Idle;
}

void RouteNavigator::request(const ModeRequest& q, ModeReply& reply, int64_t) {
  reply.ok = true;
  if (const int s = job_state_.load(std::memory_order_acquire); s != Free && s != Decoding) {
    if (q.kind != ModeRequest::Stop)
      return refuse(reply, "refused: navd is still working out the last request%s; ask again, or `stop`",
                    s == DecodingQueued ? " (it waits for the map to load)" : "");
    job_cancelled_ = true;
  }
  switch (q.kind) {
    case ModeRequest::TeachStart:
      if (mode_ != NavigatorStatus::Idle)
        return refuse(reply, "teach start: refused: navd is in %s; `stop` first", mode_name(mode_));
      if (journal_->failed())
        return refuse(reply, "teach start: refused: the map file cannot be written (%s)", journal_->error().c_str());
      queue(Job::Teach, q, reply);
      return;
    case ModeRequest::TeachStop:
      if (mode_ != NavigatorStatus::Teach) return refuse(reply, "teach stop: refused: not teaching");
      return end_teach("operator");
    case ModeRequest::Mark: {
      if (mode_ != NavigatorStatus::Teach)
        return refuse(reply, "mark: refused: not teaching (MARK names a place on the route being taught)");
      char name[kNameChars + 1];
      if (q.name[0]) std::snprintf(name, sizeof name, "%s", q.name);
      else std::snprintf(name, sizeof name, "place-%d", marked_ + 1);
      if (const mapstore::Place* p = map_.place(name))
        return refuse(reply, "mark: refused: place '%s' already names key scene %u; choose another name", name,
                      p->key_scene);
      after_teach_step(teacher_->mark(name));
      if (!q.name[0]) ++marked_;
      std::snprintf(place_, sizeof place_, "%s", name);
      const mapstore::Place* placed = map_.place(name);
      note("teach: marked '%s' at key scene %u", name, placed ? placed->key_scene : 0u);
      return;
    }
    case ModeRequest::JunctionAccept:
    case ModeRequest::JunctionReject: {
      const bool accept = q.kind == ModeRequest::JunctionAccept;
      if (mode_ == NavigatorStatus::Idle && where_proposal_) {
        // The operator answers `where`: the robot is (or is not) at that key scene.
        if (accept) current_key_scene_ = where_proposal_;
        note("idle: the operator %s key scene %u (score %.2f) as where the robot is",
             accept ? "confirmed" : "rejected", where_proposal_, where_score_);
        where_proposal_ = 0;
        return;
      }
      if (mode_ != NavigatorStatus::Teach || !teacher_->proposal())
        return refuse(reply, "junction %s: refused: no junction is proposed", accept ? "accept" : "reject");
      const Proposal p = *teacher_->proposal();
      after_teach_step(accept ? teacher_->confirm() : teacher_->reject());
      note("teach: junction %s: key scene %u %s key scene %u (score %.2f)", accept ? "accepted" : "rejected",
           p.viewed, accept ? "joins" : "stays apart from", p.candidate, p.score);
      return;
    }
    case ModeRequest::Repeat: {
      if (mode_ != NavigatorStatus::Idle)
        return refuse(reply, "repeat: refused: navd is in %s; `stop` first", mode_name(mode_));
      if (map_.places.empty()) return refuse(reply, "repeat: refused: the map has no places (MARK some while teaching)");
      if (q.name[0] && !map_.place(q.name)) return refuse(reply, "repeat: refused: the map has no place '%s'", q.name);
      if (current_key_scene_ == 0)
        return refuse(reply, "repeat: refused: where the robot is is not known (after a restart: `navctl where`, "
                             "then confirm)");
      // Default goal: the end of the route taught last (its last place).
      std::snprintf(job_.goal, sizeof job_.goal, "%s", q.name[0] ? q.name : map_.places.back().name.c_str());
      job_.current = current_key_scene_;
      queue(Job::Repeat, q, reply);
      return;
    }
    case ModeRequest::Where:
      if (mode_ != NavigatorStatus::Idle) return refuse(reply, "where: refused: navd is in %s", mode_name(mode_));
      if (grey_.empty()) return refuse(reply, "where: refused: no camera frame yet");
      if (map_.key_scenes.empty()) return refuse(reply, "where: refused: the map is empty (teach a route first)");
      grey_.copyTo(job_.grey);
      if (bgr_.empty()) job_.bgr.release();
      else bgr_.copyTo(job_.bgr);
      queue(Job::Locate, q, reply);
      return;
    case ModeRequest::Stop:
      if (mode_ == NavigatorStatus::Teach) return end_teach(q.reason[0] ? q.reason : "stop");
      if (mode_ != NavigatorStatus::Idle) {
        if (repeater_) repeater_->stop();
        note("%s -> idle: %s", mode_name(mode_), q.reason[0] ? q.reason : "stop");
        mode_ = NavigatorStatus::Idle;
        servoable_ = false;
        markers_ = 0;
      }
      return;
  }
  refuse(reply, "unknown request");
}

void RouteNavigator::status(NavigatorStatus& out) const {
  out = NavigatorStatus{};
  out.mode = mode_;
  out.has_map = true;
  out.key_scenes = static_cast<uint32_t>(map_.key_scenes.size());
  out.durable_key_scenes = durable_key_scenes();
  if (const int s = job_state_.load(std::memory_order_acquire); s == Decoding || s == DecodingQueued) {
    out.map_loading = true;
    out.decoded_key_scenes = decoded_.load(std::memory_order_relaxed);
  }
  out.current_key_scene = current_key_scene_;
  std::snprintf(out.place, sizeof out.place, "%s", place_);
  if (mode_ == NavigatorStatus::Repeat || mode_ == NavigatorStatus::Blocked)
    std::snprintf(out.goal, sizeof out.goal, "%s", goal_);
  if (teacher_ && teacher_->proposal()) {
    out.proposal = true;
    out.proposal_key_scene = teacher_->proposal()->candidate;
    out.proposal_score = teacher_->proposal()->score;
  }
  out.markers = markers_;
  out.servoable = servoable_;
  std::snprintf(out.note, sizeof out.note, "%s", note_);
  std::snprintf(out.recovery, sizeof out.recovery, "%s", recovery_);
  out.transitions = transitions_;
  out.frame_seq = frame_seq_;
  if (mode_ == NavigatorStatus::Repeat || mode_ == NavigatorStatus::Blocked) {
    out.prediction_key_scene = prediction_.key_scene;
    out.prediction_failure = prediction_.failure;
    out.predicted = prediction_.count;
    for (int i = 0; i < prediction_.count; ++i)
      out.prediction_sigma_px = std::max(out.prediction_sigma_px, prediction_.sigma_px[i]);
    out.prediction_right_m = prediction_.right_m;
    out.prediction_forward_m = prediction_.forward_m;
    out.prediction_yaw_rad = prediction_.yaw_rad;
  }
}

}  // namespace pipeline
