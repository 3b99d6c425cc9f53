// navd's navigator: the operator's states over one map file. In `teach` it
// runs the Teacher on every frame (teleop moves the robot; the navigator
// only holds), journalling each map edit through MapJournal so a key scene
// is on disk within a second; in `idle` it holds still. It is opened once at
// start-up, which recovers the map file: a torn tail is cut off, and a teach
// session a crash interrupted ends at its last durable key scene (status
// says so). It never moves the robot on its own after a restart: a repeat
// needs an operator's request.
// Runs on the tracking loop (frames and requests). What allocates or may
// take long runs on the navigator's worker thread instead, never on the
// loop: building the Teacher (`teach start`), planning a repeat (`repeat`)
// and relocalising (`where`). Those requests are answered through poll()
// once the worker is done, and the answer is discarded, not applied, when it
// comes after the asker's deadline; while one is under way every other
// request but `stop` is refused, so the worker reads a map nobody changes.
// Teachers and Repeaters the loop lets go of are destroyed on the worker too.
// The map is opened with its templates and thumbnails still coded (most of a
// big map's open) and the worker decodes them first: a request that needs
// them waits for that, the others are answered meanwhile. Status says how
// far the decoding has come; a request still waiting for it when its asker's
// deadline passes is refused with that figure ("the map is still loading"),
// not queued behind the asker's back.
#pragma once

#include <opencv2/core.hpp>

#include <array>
#include <atomic>
#include <functional>
#include <memory>
#include <string>
#include <thread>

#include "map_store/model.hpp"
#include "pipeline/camera_model.hpp"
#include "pipeline/map_journal.hpp"
#include "pipeline/navigator.hpp"
#include "pipeline/relocaliser.hpp"
#include "pipeline/repeater.hpp"
#include "pipeline/teacher.hpp"
#include "rt/result.hpp"

namespace pipeline {

struct RouteNavigatorConfig {
  std::string map_file;
  CameraModel camera;
  TeacherConfig teacher;
  RepeatConfig repeat;
  RelocaliserConfig relocaliser;
  MapJournalConfig journal;
  // A repeat that the Repeater calls servoing while the robot stands still
  // (odometry within 5 cm and 1 degree of turret of where it stood when
  // this began: a dithering base stands still too) and no key scene is
  // passed, no target or leg begun, for this long fails, saying so in the
  // note (navd.yaml repeat.no_progress_s). The Repeater ends a stopped
  // search itself (max_blocked_s) but not a servo law that asks for no
  // motion short of its tolerance: the demo's repeat to building_loop's
  // crossing stood like that for 100 s, 40 cm short, until the script's
  // timeout. 30 s: as long as the Repeater lets a blocked spell
  // last (max_blocked_s), which this is in all but name, and longer than
  // its goal settle (goal_settle_s, 25 s), so a goal it would accept at the
  // loose tolerance is accepted first.
  double no_progress_s = 30.0;
  // Called on the worker after each key scene the deferred decoding has
  // done (of how many); navd logs the end of a big map's loading.
  std::function<void(std::size_t decoded, std::size_t key_scenes)> decoded;
};

class RouteNavigator final : public Navigator {
 public:
  // Opens or creates the map file; `recovery` receives what recovery did
  // (empty when the file was clean or new). Errors name the file.
  static rt::Result<std::unique_ptr<RouteNavigator>> open(const RouteNavigatorConfig& config, std::string& recovery);
  ~RouteNavigator() override;

  NavigatorOutput on_frame(const cv::Mat& frame, uint64_t frame_seq, const MarkerPredictions& prediction,
                           const OdometrySample& odometry, int64_t now_ns) override;
  void request(const ModeRequest& request, ModeReply& reply, int64_t now_ns) override;
  bool poll(ModeReply& reply, int64_t now_ns) override;
  void status(NavigatorStatus& out) const override;
  std::optional<CameraModel> camera_model() const override { return config_.camera; }

  const mapstore::Map& map() const { return map_; }
  // Seals the journal; the first I/O error, if any. Not from the tracking loop.
  rt::Status close();

 private:
  RouteNavigator(const RouteNavigatorConfig& config, std::unique_ptr<MapJournal> journal, mapstore::Map map,
                 const std::string& recovery);
  void note(const char* fmt, ...) __attribute__((format(printf, 2, 3)));
  void after_teach_step(const TeachStep& step);
  void end_teach(const char* why);
  void after_repeat_step(const RepeatStatus& st);
  // The no-progress supervision (no_progress_s), after each repeat step;
  // true when it ended the repeat.
  bool no_progress(const RepeatStatus& st, const OdometrySample& odometry, double t_s);
  // The key scene servoed to, its markers and those the Repeater tracks now.
  void fill_predictor_input(PredictorInput& in) const;
  uint32_t durable_key_scenes() const;

  // One request worked out off the tracking loop. The loop owns it while
  // Free or Done, the worker while Queued.
  struct Job {
    enum Kind : uint8_t { None, Teach, Repeat, Locate } kind = None;
    uint64_t ticket = 0;
    int64_t deadline_ns = 0;
    uint32_t current = 0;              // Repeat: from this key scene ...
    char goal[kNameChars + 1] = {};    // ... to this place
    cv::Mat grey, bgr;                 // Locate: the view
    // What the worker made of it.
    std::unique_ptr<Teacher> teacher;
    std::unique_ptr<Repeater> repeater;
    char refused[160] = {};            // empty: done
    double upgraded_ms = 0.0;          // Teach: the map's format upgrade took this long (0: none) ...
    uint32_t version = 0;              // ... and the format it is in now
    uint32_t proposal = 0;             // Locate
    float score = 0.0f;
    double right_m = 0.0, forward_m = 0.0, yaw_rad = 0.0;
    // Let go of by the loop; destroyed by the worker when it next runs.
    std::unique_ptr<Teacher> retired_teacher;
    std::unique_ptr<Repeater> retired_repeater;
  };
  // Decoding: the worker decodes the map's templates and thumbnails, left
  // coded at open, before anything else; a job queued meanwhile
  // (DecodingQueued) runs right after.
  enum JobState : int { Free, Queued, Done, Quit, Decoding, DecodingQueued };
  void queue(Job::Kind kind, const ModeRequest& q, ModeReply& reply);
  void work();
  void run(Job& job);
  void apply(Job& job, ModeReply& reply, int64_t now_ns);

  RouteNavigatorConfig config_;
  mapstore::Map map_;
  std::unique_ptr<MapJournal> journal_;
  JournalSink sink_;
  std::unique_ptr<Teacher> teacher_;
  std::unique_ptr<Repeater> repeater_;
  Job job_;
  std::atomic<int> job_state_{Decoding};
  char decode_error_[160] = {};  // the worker's, before it leaves Decoding
  std::atomic<uint32_t> decoded_{0};  // key scenes decoded so far (status)
  bool job_cancelled_ = false;  // STOP came while the job was under way
  // The worker's own: rebuilt when the map has grown since it was built.
  std::unique_ptr<Relocaliser> relocaliser_;
  std::size_t relocaliser_key_scenes_ = 0, relocaliser_locations_ = 0;
  std::thread worker_;
  uint32_t where_proposal_ = 0;  // a relocalisation waiting for the operator's confirmation
  float where_score_ = 0.0f;
  NavigatorStatus::Mode mode_ = NavigatorStatus::Idle;
  cv::Mat grey_, bgr_;  // the last frame (grey, and colour when the camera gives it), reused
  uint32_t current_key_scene_ = 0;
  char place_[kNameChars + 1] = {};  // the last place marked or reached
  char goal_[kNameChars + 1] = {};
  int marked_ = 0;  // places named place-N so far
  int markers_ = 0;
  bool servoable_ = false;
  // (journal ticket, key scenes in the map once it is durable), oldest
  // first: status counts what is on disk, not what is queued.
  std::array<std::pair<uint64_t, uint32_t>, 64> pending_{};
  std::size_t pending_n_ = 0;
  uint32_t durable_floor_ = 0;
  char note_[160] = {};
  char recovery_[160] = {};
  uint64_t transitions_ = 0;
  uint64_t frame_seq_ = 0;
  MarkerPredictions prediction_;  // the predictor thread's latest, for status
  // The no-progress supervision: where the traversal was (last key scene,
  // target, leg) and the odometry when it last advanced or the robot last
  // moved, the seconds servoed since (< 0: not yet begun), and the last
  // frame's time.
  struct Progress {
    uint32_t key_scene = 0, target = 0;
    std::size_t leg = 0;
    double x_m = 0.0, y_m = 0.0, turret_rad = 0.0;
    double still_s = -1.0;
    double last_s = -1.0;
  } progress_;
};

}  // namespace pipeline
