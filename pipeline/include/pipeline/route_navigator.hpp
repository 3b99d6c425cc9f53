// navd's navigator: the operator's states over one map file. In `teach` it
// runs the Teacher on every frame (teleop moves the robot; the navigator
// only holds), journalling each map edit through MapJournal so a key scene
// is on disk within a second; in `idle` it holds still. It is opened once at
// start-up, which recovers the map file: a torn tail is cut off, and a teach
// session a crash interrupted ends at its last durable key scene (status
// says so). It never moves the robot on its own after a restart: a repeat
// needs an operator's request.
// Runs on the tracking loop (frames and requests); Teacher creation on
// `teach start` allocates, per-frame teaching reuses what it holds.
#pragma once

#include <opencv2/core.hpp>

#include <array>
#include <memory>
#include <string>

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
};

class RouteNavigator final : public Navigator {
 public:
  // Opens or creates the map file; `recovery` receives what recovery did
  // (empty when the file was clean or new). Errors name the file.
  static rt::Result<std::unique_ptr<RouteNavigator>> open(const RouteNavigatorConfig& config, std::string& recovery);
  ~RouteNavigator() override;

  NavigatorOutput on_frame(const cv::Mat& frame, uint64_t frame_seq, const Prediction& prediction,
                           const OdometrySample& odometry, int64_t now_ns) override;
  void request(const ModeRequest& request, ModeReply& reply, int64_t now_ns) override;
  void status(NavigatorStatus& out) const override;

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
  void where(ModeReply& reply);
  uint32_t durable_key_scenes() const;

  RouteNavigatorConfig config_;
  mapstore::Map map_;
  std::unique_ptr<MapJournal> journal_;
  JournalSink sink_;
  std::unique_ptr<Teacher> teacher_;
  std::unique_ptr<Repeater> repeater_;
  std::unique_ptr<Relocaliser> relocaliser_;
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
};

}  // namespace pipeline
