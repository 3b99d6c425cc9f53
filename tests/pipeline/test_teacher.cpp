// Teaching on synthetic scene streams: the scene-change rule with hysteresis,
// and the Figure 1 builder branch by branch (unfamiliar append, convergence
// with a split, a loop back onto the sequence being recorded, the oracle's
// accept and reject, auto-confirm, familiar following, divergence, MARK,
// stop), with the sink receiving exactly the edits that rebuild the map.
// Then the Teacher on rendered frames of the shipped worlds: markers acquired
// and tracked with ids that live as long as the marker, key scenes only at
// marker events, depths from the odometry baseline that agree with the
// simulator's truth, and per-frame tracking that does not allocate between
// key scenes.
#include <doctest/doctest.h>

#include <opencv2/imgproc.hpp>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <initializer_list>
#include <iomanip>
#include <sstream>
#include <set>

#include "alloc_counter.hpp"
#include "map_store/map_file.hpp"
#include "map_store/records.hpp"
#include "pipeline/map_journal.hpp"
#include "pipeline/planner.hpp"
#include "pipeline/teacher.hpp"
#include "guide.hpp"
#include "renderer.hpp"
#include "sim_loop.hpp"

namespace {

using mapstore::Reason;
using pipeline::MapBuilder;
using pipeline::Scene;
using pipeline::ViewedScene;

// A marker's appearance is its id modulo 1000: a later run sees the same
// things under new tracking ids (run * 1000 + appearance).
pipeline::Marker marker(uint32_t id, bool tracked = true) {
  pipeline::Marker m;
  m.id = id;
  m.kind = pipeline::MarkerKind::Rectangle;
  m.state.tracked = tracked;
  m.state.position = {static_cast<float>(id % 1000), 10.0f};
  m.state.corners = {{{0, 0}, {10, 0}, {10, 10}, {0, 10}}};
  m.descriptor.aspect = 1.0f;
  return m;
}

Scene scene_of(std::initializer_list<uint32_t> ids) {
  Scene s;
  for (uint32_t id : ids) s.markers.push_back(marker(id));
  return s;
}

ViewedScene viewed(std::initializer_list<uint32_t> ids, uint64_t frame = 0) {
  ViewedScene v;
  v.scene = scene_of(ids);
  v.frame_seq = frame;
  v.file = std::string("f").append(std::to_string(frame)).append(".png");
  v.pose = {0.1 * frame, 0.0, 0.0, 0.0};
  return v;
}

// Shared appearances over the larger scene: equivalent from one half.
pipeline::Equivalence by_appearance(const Scene& a, const Scene& b) {
  std::size_t shared = 0;
  for (const auto& x : a.markers)
    for (const auto& y : b.markers) shared += x.id % 1000 == y.id % 1000;
  const std::size_t n = std::max(a.markers.size(), b.markers.size());
  pipeline::Equivalence e;
  e.score = n == 0 ? 0.0f : static_cast<float>(shared) / static_cast<float>(n);
  e.equivalent = e.score >= 0.5f;
  return e;
}

// Replays the edits it receives onto its own map: the journal's view.
class ReplayingSink : public pipeline::MapEditSink {
 public:
  explicit ReplayingSink(mapstore::Map start = {}) : map(std::move(start)) {}
  void key_scene(const mapstore::KeyScene& k, bool append, std::span<const mapstore::OdometrySample> t) override {
    CHECK(map.add_key_scene(k, append, t).empty());
  }
  void append(uint32_t s, uint32_t k, std::span<const mapstore::OdometrySample> t) override {
    CHECK(map.append(s, k, t).empty());
  }
  void split(uint32_t s, uint32_t i, uint32_t n) override { CHECK(map.split(s, i, n).empty()); }
  void location(const mapstore::Location& l) override { CHECK(map.put_location(l).empty()); }
  void place(const mapstore::Place& p) override { CHECK(map.put_place(p).empty()); }
  mapstore::Map map;
};

std::vector<uint32_t> keys(const mapstore::Map& m, uint32_t seq) {
  const auto* s = m.sequence(seq);
  return s == nullptr ? std::vector<uint32_t>{} : s->key_scenes;
}

// Merges a convergence unasked from a score of 0.9 (teach.auto_confirm_score).
pipeline::TeachConfig auto_confirming() {
  pipeline::TeachConfig c;
  c.auto_confirm_score = 0.9;
  return c;
}

// A first run through a turn on the spot: key scene 1 {1}, then `poor` key
// scenes holding nothing the matcher recognises even in themselves, then
// {5} and {6}, the last two key scenes.
mapstore::Map taught_turn(uint64_t poor) {
  mapstore::Map map;
  MapBuilder first(map, nullptr, {}, by_appearance);
  first.scene_change(viewed({1001}, 1), Reason::Appeared);
  for (uint64_t f = 2; f <= poor + 1; ++f) first.scene_change(viewed({}, f), Reason::Disappeared);
  first.scene_change(viewed({1005}, poor + 2), Reason::Appeared);
  first.stop(viewed({1006}, poor + 3));
  return map;
}

// First run: five key scenes whose markers are appearances 1..5.
mapstore::Map first_run() {
  mapstore::Map map;
  MapBuilder b(map, nullptr, {}, by_appearance);
  for (uint32_t a = 1; a <= 5; ++a) b.scene_change(viewed({1000 + a}, a), Reason::Appeared);
  b.stop(viewed({1005}, 6));
  return map;
}

}  // namespace

TEST_CASE("teach selector: a marker appears only after N stable frames; the current scene is recorded") {
  pipeline::TeachConfig c;
  c.appear_frames = 3;
  pipeline::KeySceneSelector sel(c);
  pipeline::TeachFrame f;
  // Flicker: tracked twice, then gone.
  for (uint64_t i = 1; i <= 2; ++i) {
    f.seq = i;
    CHECK(sel.step(scene_of({7}), f).empty());
  }
  f.seq = 3;
  CHECK(sel.step(Scene{}, f).empty());
  // Stable: appears on its third frame.
  for (uint64_t i = 4; i <= 5; ++i) {
    f.seq = i;
    CHECK(sel.step(scene_of({7}), f).empty());
  }
  f.seq = 6;
  f.file = "six.png";
  f.pose = {1.5, 2.5, 0.1, 0.2};
  const auto ch = sel.step(scene_of({7}), f);
  REQUIRE(ch.size() == 1);
  CHECK(ch[0].reason == Reason::Appeared);
  CHECK(ch[0].viewed->frame_seq == 6);
  CHECK(ch[0].viewed->file == "six.png");
  CHECK(ch[0].viewed->pose == mapstore::Pose{1.5, 2.5, 0.1, 0.2});
  REQUIRE(ch[0].viewed->scene.markers.size() == 1);
  CHECK(ch[0].viewed->scene.markers[0].id == 7);
}

TEST_CASE("teach selector: a marker lost for fewer than M frames has not disappeared; after M, the last scene holding it is recorded") {
  pipeline::TeachConfig c;
  c.appear_frames = 1;
  c.disappear_frames = 3;
  pipeline::KeySceneSelector sel(c);
  pipeline::TeachFrame f;
  f.seq = 1;
  REQUIRE(sel.step(scene_of({1, 2}), f).size() == 1);  // both appear at once: one change
  // 2 flickers out for two frames and returns: nothing.
  for (uint64_t i = 2; i <= 3; ++i) {
    f.seq = i;
    CHECK(sel.step(scene_of({1}), f).empty());
  }
  f.seq = 4;
  CHECK(sel.step(scene_of({1, 2}), f).empty());
  // Untracked counts as lost: 2 is gone for good after frame 5.
  Scene lost = scene_of({1, 2});
  lost.markers[1].state.tracked = false;
  for (uint64_t i = 5; i <= 6; ++i) {
    f.seq = i;
    CHECK(sel.step(lost, f).empty());
  }
  f.seq = 7;
  const auto ch = sel.step(lost, f);
  REQUIRE(ch.size() == 1);
  CHECK(ch[0].reason == Reason::Disappeared);
  CHECK(ch[0].viewed->frame_seq == 4);  // the last frame that still held 2
  CHECK(ch[0].viewed->scene.markers.size() == 2);
  CHECK(sel.current().scene.markers.size() == 1);
}

TEST_CASE("teach builder: unfamiliar, every scene change is appended to S_new; stop ends it") {
  mapstore::Map map;
  ReplayingSink sink;
  MapBuilder b(map, &sink, {}, by_appearance);
  b.odometry(0.0, {0.0, 0, 0, 0});
  b.scene_change(viewed({1}, 1), Reason::Appeared);
  for (int i = 1; i <= 10; ++i) b.odometry(0.1 * i, {0.06 * i, 0, 0, 0});  // every other one kept
  b.scene_change(viewed({2}, 2), Reason::Disappeared);
  b.stop(viewed({3}, 3));
  CHECK_FALSE(b.familiar());
  CHECK(keys(map, 1) == std::vector<uint32_t>{1, 2, 3});
  CHECK(map.key_scene(1)->reason == Reason::Start);
  CHECK(map.key_scene(2)->reason == Reason::Disappeared);
  CHECK(map.key_scene(3)->reason == Reason::End);
  CHECK(map.key_scene(2)->frame.file == "f2.png");
  CHECK(map.key_scene(2)->servoable);  // one rectangle is enough
  REQUIRE(map.sequence(1)->trails.size() == 2);
  CHECK(map.sequence(1)->trails[0].size() == 5);
  CHECK(sink.map == map);
}

TEST_CASE("teach builder: convergence onto another sequence is proposed, confirmed, and splits it") {
  mapstore::Map map = first_run();
  ReplayingSink sink(map);
  MapBuilder b(map, &sink, {}, by_appearance);
  b.scene_change(viewed({2009}, 1), Reason::Appeared);  // new ground: key scene 7 of sequence 2
  CHECK_FALSE(b.proposal().has_value());
  b.scene_change(viewed({2003}, 2), Reason::Appeared);  // looks like key scene 3
  REQUIRE(b.proposal().has_value());
  CHECK(b.proposal()->viewed == 8);
  CHECK(b.proposal()->candidate == 3);
  CHECK(b.proposal()->score == doctest::Approx(1.0));
  CHECK_FALSE(b.familiar());  // nothing merges until the operator says so
  b.confirm();
  CHECK(b.familiar());
  CHECK(b.possible() == std::vector<uint32_t>{4});
  CHECK(keys(map, 1) == std::vector<uint32_t>{1, 2, 3});
  CHECK(keys(map, 3) == std::vector<uint32_t>{3, 4, 5, 6});
  CHECK(keys(map, 2) == std::vector<uint32_t>{7, 8});
  REQUIRE(map.locations.size() == 1);
  CHECK(map.locations[0].kind == mapstore::LocationKind::Convergence);
  CHECK(map.locations[0].key_scenes == std::vector<uint32_t>{3, 8});
  CHECK(sink.map == map);
}

TEST_CASE("teach builder: a rejected proposal merges nothing; auto-confirm merges at its score") {
  SUBCASE("reject") {
    mapstore::Map map = first_run();
    MapBuilder b(map, nullptr, {}, by_appearance);
    b.scene_change(viewed({2003}, 1), Reason::Appeared);
    REQUIRE(b.proposal().has_value());
    b.reject();
    CHECK_FALSE(b.proposal().has_value());
    b.scene_change(viewed({2009}, 2), Reason::Appeared);
    CHECK_FALSE(b.familiar());
    CHECK(map.locations.empty());
    CHECK(keys(map, 2) == std::vector<uint32_t>{7, 8});
  }
  SUBCASE("unanswered: the next scene change replaces it") {
    mapstore::Map map = first_run();
    MapBuilder b(map, nullptr, {}, by_appearance);
    b.scene_change(viewed({2003}, 1), Reason::Appeared);
    b.scene_change(viewed({2009}, 2), Reason::Appeared);
    CHECK_FALSE(b.proposal().has_value());
    CHECK(map.locations.empty());
  }
  SUBCASE("auto-confirm") {
    mapstore::Map map = first_run();
    MapBuilder b(map, nullptr, auto_confirming(), by_appearance);
    b.scene_change(viewed({2003, 2009}, 1), Reason::Appeared);  // score 0.5: proposed only
    CHECK_FALSE(b.familiar());
    CHECK(b.proposal().has_value());
    b.scene_change(viewed({2004}, 2), Reason::Appeared);  // score 1.0: merged unasked
    CHECK(b.familiar());
    CHECK(map.locations.size() == 1);
  }
}

TEST_CASE("teach builder: a loop back onto the sequence being recorded splits it at the matched scene") {
  mapstore::Map map;
  ReplayingSink sink;
  MapBuilder b(map, &sink, {}, by_appearance);
  for (uint32_t a = 1; a <= 5; ++a) b.scene_change(viewed({1000 + a}, a), Reason::Appeared);
  // Too recent to be a loop: no proposal for the scene just seen.
  b.scene_change(viewed({1005, 1105}, 6), Reason::Appeared);
  CHECK_FALSE(b.proposal().has_value());
  b.scene_change(viewed({2002}, 7), Reason::Appeared);  // back at key scene 2
  REQUIRE(b.proposal().has_value());
  CHECK(b.proposal()->candidate == 2);
  b.confirm();
  CHECK(keys(map, 1) == std::vector<uint32_t>{1, 2});
  CHECK(keys(map, 2) == std::vector<uint32_t>{2, 3, 4, 5, 6, 7});
  CHECK(map.locations[0].key_scenes == std::vector<uint32_t>{2, 7});
  CHECK(b.possible() == std::vector<uint32_t>{3});
  CHECK(sink.map == map);
}

TEST_CASE("teach builder: familiar, matching scene changes follow the sequence and record nothing") {
  mapstore::Map map = first_run();
  const pipeline::TeachConfig c = auto_confirming();
  MapBuilder b(map, nullptr, c, by_appearance);
  b.scene_change(viewed({2002}, 1), Reason::Appeared);
  REQUIRE(b.familiar());
  const std::size_t recorded = map.key_scenes.size();
  b.scene_change(viewed({2003}, 2), Reason::Appeared);  // P = {3}: s_i = 3
  CHECK(b.possible() == std::vector<uint32_t>{4});
  b.scene_change(viewed({2003, 2077}, 3), Reason::Appeared);  // still s_i: an event the first run did not have
  CHECK(b.possible() == std::vector<uint32_t>{4});
  b.scene_change(viewed({2004}, 4), Reason::Disappeared);
  CHECK(b.possible() == std::vector<uint32_t>{5});
  CHECK(b.familiar());
  CHECK(map.key_scenes.size() == recorded);
}

TEST_CASE("teach builder: divergence splits the followed sequence, marks a location and starts S_new = (s_i, s_viewed)") {
  mapstore::Map map = first_run();
  ReplayingSink sink(map);
  const pipeline::TeachConfig c = auto_confirming();
  MapBuilder b(map, &sink, c, by_appearance);
  b.scene_change(viewed({2002}, 1), Reason::Appeared);  // converge on 2 (key scene 7 of sequence 2)
  b.scene_change(viewed({2003}, 2), Reason::Appeared);  // follow to 3
  b.scene_change(viewed({2042}, 3), Reason::Appeared);  // somewhere new: diverge after 3
  CHECK_FALSE(b.familiar());
  CHECK(keys(map, 1) == std::vector<uint32_t>{1, 2});
  CHECK(keys(map, 3) == std::vector<uint32_t>{2, 3});
  CHECK(keys(map, 4) == std::vector<uint32_t>{3, 4, 5, 6});
  CHECK(keys(map, 5) == std::vector<uint32_t>{3, 8});
  const auto at3 = std::find_if(map.locations.begin(), map.locations.end(), [](const mapstore::Location& l) {
    return l.key_scenes == std::vector<uint32_t>{3};
  });
  REQUIRE(at3 != map.locations.end());
  CHECK(at3->kind == mapstore::LocationKind::Divergence);
  CHECK(b.recording() == 5);
  CHECK(sink.map == map);
}

TEST_CASE("teach builder: familiar, key scenes and views too poor to recognise (a turn on the spot) are passed, not diverged at") {
  // First run: 1 {1}, then a turn whose key scenes 2..4 hold nothing the
  // matcher can recognise even in themselves, then 5 {5}, 6 {6}.
  mapstore::Map map = taught_turn(3);
  REQUIRE(map.key_scenes.size() == 6);
  const pipeline::TeachConfig c = auto_confirming();  // follow_lookahead 1, diverge_after 1
  MapBuilder b(map, nullptr, c, by_appearance);
  b.scene_change(viewed({2001}, 1), Reason::Appeared);
  REQUIRE(b.familiar());
  const std::size_t recorded = map.key_scenes.size();
  // The turn again: views that say nothing either way.
  b.scene_change(viewed({}, 2), Reason::Disappeared);
  b.scene_change(viewed({}, 3), Reason::Disappeared);
  CHECK(b.familiar());
  // Past it, one step ahead of s_i = 1 is 5: the turn's key scenes are no step.
  b.scene_change(viewed({2005}, 4), Reason::Appeared);
  CHECK(b.familiar());
  CHECK(b.viewing() == 5);
  CHECK(map.key_scenes.size() == recorded);
  CHECK(std::count_if(map.locations.begin(), map.locations.end(), [](const mapstore::Location& l) {
          return l.kind != mapstore::LocationKind::Convergence;
        }) == 0);
  // A recognisable view that matches nothing still diverges (diverge_after 1),
  // and the poor views before it are recorded with it.
  b.scene_change(viewed({}, 5), Reason::Disappeared);
  b.scene_change(viewed({2042}, 6), Reason::Appeared);
  CHECK_FALSE(b.familiar());
  CHECK(map.key_scenes.size() == recorded + 2);
}

TEST_CASE("teach builder: MARK names a key scene recorded where it is pressed, unfamiliar or following") {
  mapstore::Map map = first_run();
  ReplayingSink sink(map);
  const pipeline::TeachConfig c = auto_confirming();
  MapBuilder b(map, &sink, c, by_appearance);
  b.mark("dock", viewed({2050}, 1));
  REQUIRE(map.place("dock") != nullptr);
  const auto* dock = map.key_scene(map.place("dock")->key_scene);
  CHECK(dock->reason == Reason::Mark);
  CHECK(dock->frame.seq == 1);
  b.scene_change(viewed({2004}, 2), Reason::Appeared);
  REQUIRE(b.familiar());
  REQUIRE(b.viewing() == 4);
  // Following, MARK 0.27 m past key scene 4 (taught at x 0.4), the view
  // still matching it: the place is where the robot stands, not 4.
  ViewedScene at = viewed({2004, 2088}, 3);
  at.pose.x_m = 0.67;
  b.mark("office", at);
  REQUIRE(map.place("office") != nullptr);
  const uint32_t office = map.place("office")->key_scene;
  const auto* k = map.key_scene(office);
  REQUIRE(k != nullptr);
  CHECK(office != 4);
  CHECK(k->reason == Reason::Mark);
  CHECK(k->frame.seq == 3);
  CHECK(k->pose.x_m == doctest::Approx(0.67));
  // On a spur of its own from 4, which becomes a choice point (4's
  // location, where this run converged, is now both); the follow goes on
  // from 4.
  const uint32_t spur = k->sequence;
  CHECK(keys(map, spur) == std::vector<uint32_t>{4, office});
  const auto at4 = std::find_if(map.locations.begin(), map.locations.end(), [](const mapstore::Location& l) {
    return std::find(l.key_scenes.begin(), l.key_scenes.end(), 4u) != l.key_scenes.end();
  });
  REQUIRE(at4 != map.locations.end());
  CHECK(at4->kind == mapstore::LocationKind::Both);
  CHECK(b.familiar());
  CHECK(b.viewing() == office);  // the robot stands at the place, not at 4
  // The robot's own view of the place matches the place best, but the
  // follow does not step onto the spur: it stays on 4 (the robot still at
  // the place), then moves to 5.
  b.scene_change(viewed({2004, 2088}, 4), Reason::Appeared);
  CHECK(b.familiar());
  CHECK(b.viewing() == office);
  b.scene_change(viewed({2005}, 5), Reason::Appeared);
  CHECK(b.viewing() == 5);
  CHECK(keys(map, spur) == std::vector<uint32_t>{4, office});
  // The place lies on the graph both ways: reached from 4 by the spur, and
  // left through 4 again; a path past 4 does not detour through it.
  const pipeline::Path to = pipeline::plan_path(map, 2, "office");
  REQUIRE(to.ok());
  REQUIRE(to.steps.size() == 4);
  CHECK(to.steps[2].key_scene == 4);
  CHECK(to.steps[3].key_scene == office);
  const pipeline::Path from = pipeline::plan_path(map, office, 6);
  REQUIRE(from.ok());
  CHECK(from.steps[1].key_scene == 4);
  const pipeline::Path past = pipeline::plan_path(map, 2, 6);
  REQUIRE(past.ok());
  for (const auto& step : past.steps) CHECK(step.key_scene != office);
  CHECK(sink.map == map);
}

TEST_CASE("teach builder: a MARK while following cut short after any of its edits opens, and says where it ends") {
  // The edits a MARK while following makes, in the order the journal gets
  // them, one record each (MapJournal); navd killed between any two leaves
  // that prefix on disk.
  struct Recording : pipeline::MapEditSink {
    std::vector<std::function<std::string(mapstore::Map&)>> edits;
    void key_scene(const mapstore::KeyScene& k, bool append, std::span<const mapstore::OdometrySample> t) override {
      edits.push_back([k, append, t = mapstore::Trail(t.begin(), t.end())](mapstore::Map& m) {
        return m.add_key_scene(k, append, t);
      });
    }
    void append(uint32_t s, uint32_t k, std::span<const mapstore::OdometrySample> t) override {
      edits.push_back([s, k, t = mapstore::Trail(t.begin(), t.end())](mapstore::Map& m) { return m.append(s, k, t); });
    }
    void split(uint32_t s, uint32_t i, uint32_t n) override {
      edits.push_back([=](mapstore::Map& m) { return m.split(s, i, n); });
    }
    void location(const mapstore::Location& l) override {
      edits.push_back([l](mapstore::Map& m) { return m.put_location(l); });
    }
    void place(const mapstore::Place& p) override {
      edits.push_back([p](mapstore::Map& m) { return m.put_place(p); });
    }
  };
  const mapstore::Map before = first_run();
  mapstore::Map map = before;
  Recording sink;
  MapBuilder b(map, &sink, auto_confirming(), by_appearance);
  b.scene_change(viewed({2004}, 1), Reason::Appeared);
  REQUIRE(b.familiar());
  const std::size_t following = sink.edits.size();  // the convergence's own
  b.mark("office", viewed({2004, 2088}, 2));
  const uint32_t office = map.place("office")->key_scene;
  REQUIRE(sink.edits.size() > following + 3);
  for (std::size_t n = following; n <= sink.edits.size(); ++n) {
    CAPTURE(n);
    mapstore::Map cut = before;
    for (std::size_t i = 0; i < n; ++i) REQUIRE(sink.edits[i](cut).empty());
    // The taught route is whole, as before the MARK.
    CHECK(pipeline::plan_path(cut, 1, 6).ok());
    if (cut.key_scene(office) == nullptr) continue;
    // The place's key scene is reached from where it was marked ...
    CHECK(pipeline::plan_path(cut, 1, office).ok());
    // ... and a repeat from it goes on, or says why it cannot.
    const pipeline::Path on = pipeline::plan_path(cut, office, 6);
    if (!on.ok())
      CHECK(on.refusal.find("nothing was taught onward from key scene " + std::to_string(office)) != std::string::npos);
    const bool way_back = std::any_of(cut.sequences.begin(), cut.sequences.end(), [&](const mapstore::Sequence& q) {
      return q.key_scenes == std::vector<uint32_t>{office, 4};
    });
    CHECK(on.ok() == way_back);
  }
  CHECK(map.place("office") != nullptr);
}

TEST_CASE("teach builder: following, a MARK then a divergence: the run leaves from the place, a second MARK extends the spur") {
  mapstore::Map map = first_run();
  ReplayingSink sink(map);
  const pipeline::TeachConfig c = auto_confirming();  // diverge_after 1
  MapBuilder b(map, &sink, c, by_appearance);
  b.scene_change(viewed({2003}, 1), Reason::Appeared);
  REQUIRE(b.familiar());
  REQUIRE(b.viewing() == 3);
  b.mark("a", viewed({2003, 2070}, 2));
  b.mark("b", viewed({2003, 2071}, 3));
  const uint32_t a = map.place("a")->key_scene, pb = map.place("b")->key_scene;
  const uint32_t spur = map.key_scene(a)->sequence;
  CHECK(keys(map, spur) == std::vector<uint32_t>{3, a, pb});
  CHECK(b.viewing() == pb);
  b.scene_change(viewed({2042}, 4), Reason::Appeared);  // matches nothing: the run leaves
  CHECK_FALSE(b.familiar());
  const auto& left = keys(map, spur);
  REQUIRE(left.size() == 4);
  CHECK(map.key_scene(left[3])->frame.seq == 4);
  CHECK(b.recording() == spur);
  b.stop(viewed({2043}, 5));
  CHECK(keys(map, spur).size() == 5);
  CHECK(sink.map == map);
}

TEST_CASE("teach builder: familiar past s_i through poor views, MARK names where the robot is, never the key scene before the turn") {
  // First run: 1 {1}, a turn 2..4 of nothing recognisable, 5 {5}, 6 {6}.
  const pipeline::TeachConfig c = auto_confirming();
  {
    // MARK where the view matches the key scene past the turn: the follow
    // moves on to that one, and the place is recorded there, on a spur from it.
    mapstore::Map map = taught_turn(3);
    MapBuilder b(map, nullptr, c, by_appearance);
    b.scene_change(viewed({2001}, 1), Reason::Appeared);
    REQUIRE(b.familiar());
    b.scene_change(viewed({}, 2), Reason::Disappeared);
    const std::size_t recorded = map.key_scenes.size();
    b.mark("hall", viewed({2005}, 3));
    REQUIRE(map.place("hall") != nullptr);
    const auto* k = map.key_scene(map.place("hall")->key_scene);
    REQUIRE(k != nullptr);
    CHECK(k->frame.seq == 3);
    CHECK(keys(map, k->sequence) == std::vector<uint32_t>{5, k->id});
    CHECK(b.familiar());
    CHECK(b.viewing() == k->id);  // the robot stands at the place, not at 5
    CHECK(map.key_scenes.size() == recorded + 1);
    // Teaching stopped there ends at the place: a repeat starts from it.
    b.stop(viewed({2005}, 4));
    CHECK(b.viewing() == k->id);
  }
  {
    // MARK where the view matches nothing: a new key scene at the mark, the
    // run leaving the sequence; not key scene 1, before the turn.
    mapstore::Map map = taught_turn(3);
    MapBuilder b(map, nullptr, c, by_appearance);
    b.scene_change(viewed({2001}, 1), Reason::Appeared);
    b.scene_change(viewed({}, 2), Reason::Disappeared);
    b.mark("hall", viewed({2077}, 3));
    REQUIRE(map.place("hall") != nullptr);
    const auto* k = map.key_scene(map.place("hall")->key_scene);
    REQUIRE(k != nullptr);
    CHECK(k->frame.seq == 3);
    CHECK(k->reason == Reason::Mark);
    CHECK_FALSE(b.familiar());
  }
}

TEST_CASE("teach builder: familiar, at most follow_poor_max unrecognisable key scenes in a row are passed to a look-alike") {
  // First run: 1 {1}, then 10 key scenes of nothing recognisable, 12 {5}.
  const mapstore::Map map = taught_turn(10);
  for (const int poor_max : {4, 10}) {
    CAPTURE(poor_max);
    mapstore::Map m = map;
    pipeline::TeachConfig c = auto_confirming();
    c.follow_poor_max = poor_max;
    MapBuilder b(m, nullptr, c, by_appearance);
    b.scene_change(viewed({2001}, 1), Reason::Appeared);
    REQUIRE(b.familiar());
    // A view that looks like key scene 12, ten poor key scenes ahead.
    b.scene_change(viewed({2005}, 2), Reason::Appeared);
    if (poor_max >= 10) {
      CHECK(b.familiar());
      CHECK(b.viewing() == 12);
    } else {
      CHECK_FALSE(b.familiar());  // too far to be the same path: the run leaves the sequence at 1
      CHECK(b.viewing() != 12);
    }
  }
}

TEST_CASE("teach markers: the stored form keeps what re-finds a marker") {
  pipeline::Marker m;
  m.id = 12;
  m.kind = pipeline::MarkerKind::SsdPatch;
  cv::Mat grey(21, 21, CV_8U);
  cv::randu(grey, 0, 255);
  cv::Scalar mean, sd;
  grey.convertTo(m.descriptor.patch, CV_32F);
  cv::meanStdDev(m.descriptor.patch, mean, sd);
  m.descriptor.patch = (m.descriptor.patch - mean[0]) / sd[0];
  m.state.position = {50, 60};
  m.state.size = 21;
  const auto stored = pipeline::to_stored(m);
  CHECK(stored.patch.side == 21);
  CHECK(stored.corners[0] == mapstore::Point2{39.5f, 49.5f});
  const auto back = pipeline::from_stored(stored);
  CHECK(back.state.position.x == doctest::Approx(50));
  CHECK(pipeline::descriptor_similarity(m, back) > 0.99);

  pipeline::Marker c;
  c.kind = pipeline::MarkerKind::ColourPatch;
  c.descriptor.hs_histogram = cv::Mat::zeros(30, 32, CV_32F);
  c.descriptor.hs_histogram.at<float>(3, 4) = 1.0f;
  c.descriptor.area_px = 300;
  const auto cs = pipeline::to_stored(c);
  CHECK(cs.colour.hue_bins == 30);
  CHECK(cs.colour.histogram[3 * 32 + 4] == 1.0f);
  CHECK(pipeline::descriptor_similarity(c, pipeline::from_stored(cs)) == doctest::Approx(1.0));
}

namespace {

// An orange sign as bright as its wall in grey (grey 175 and 177), its
// left edge at x0, drawn anti-aliased (4x, averaged), 640 x 480 BGR.
cv::Mat orange_sign_view(double x0) {
  constexpr int kSs = 4;
  cv::Mat big(480 * kSs, 640 * kSs, CV_8UC3, cv::Scalar(165, 175, 180));
  const double x1 = x0 + 120.5, y0 = 180.6, y1 = 270.2;
  std::vector<cv::Point> pts;
  for (const auto& [x, y] : {std::pair{x0, y0}, {x1, y0}, {x1, y1}, {x0, y1}})
    pts.emplace_back(cvRound((x + 0.5) * kSs - 0.5), cvRound((y + 0.5) * kSs - 0.5));
  cv::fillConvexPoly(big, pts, cv::Scalar(60, 160, 255));
  cv::Mat out;
  cv::resize(big, out, cv::Size(640, 480), 0, 0, cv::INTER_AREA);
  return out;
}

}  // namespace

TEST_CASE("teacher: with search.colour_rectangles a colour sign flat in grey is a rectangle on colour edges, tracked on them and stored so") {
  for (const bool colour : {false, true}) {
    CAPTURE(colour);
    pipeline::TeacherConfig c;
    c.teach.appear_frames = 3;
    c.landmark_period = 1;
    c.landmark_bands = 1;  // the whole image every frame
    c.search.colour_rectangles = colour;
    c.max_colour_patches = 0;  // rectangles only: the sign is also a colour blob
    mapstore::Map map;
    pipeline::Teacher t(map, nullptr, pipeline::CameraModel{}, c);
    int tracked = 0;
    for (int f = 0; f < 8; ++f) {
      const cv::Mat bgr = orange_sign_view(250.3 + 1.7 * f);
      cv::Mat grey;
      cv::cvtColor(bgr, grey, cv::COLOR_BGR2GRAY);
      pipeline::TeachFrame frame;
      frame.seq = static_cast<uint64_t>(f + 1);
      frame.stamp_s = f / 15.0;
      tracked += t.step(grey, bgr, frame).rectangles;
    }
    t.stop();
    int stored = 0, on_colour = 0;
    for (const auto& k : map.key_scenes)
      for (const auto& m : k.markers)
        if (m.kind == mapstore::MarkerKind::Rectangle) {
          ++stored;
          on_colour += m.rectangle.colour_edges;
        }
    if (!colour) {
      CHECK(tracked == 0);  // on grey edges the sign is not there
      CHECK(stored == 0);
      continue;
    }
    CHECK(tracked == 8);  // found in the first frame, tracked on colour in every one after
    REQUIRE(stored > 0);
    CHECK(on_colour == stored);
    // The flag survives the file: a key scene record replayed.
    const auto& k = map.key_scenes.front();
    mapstore::Map replayed;
    const auto payload = mapstore::encoded(
        [&](std::span<uint8_t> out) { return mapstore::encode_key_scene(out, k, true, {}); });
    REQUIRE(mapstore::apply_record(replayed, mapstore::RecordType::KeyScene, payload).empty());
    CHECK(replayed.key_scenes.front() == k);
    for (const auto& m : replayed.key_scenes.front().markers)
      if (m.kind == mapstore::MarkerKind::Rectangle) CHECK(pipeline::from_stored(m).descriptor.colour_edges);
  }
}

TEST_CASE("teach builder through the journal: two sessions on one map file replay to the builder's map") {
  const auto dir = std::filesystem::temp_directory_path() / ("navd-teach-" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const std::string path = (dir / "taught.navmap").string();
  const pipeline::TeachConfig c = auto_confirming();
  mapstore::Map expected;
  for (int session = 1; session <= 2; ++session) {
    CAPTURE(session);
    mapstore::Map map;
    std::string note;
    auto opened = pipeline::MapJournal::open(path, map, note);
    REQUIRE(opened.ok());
    CHECK(map == expected);  // the first session starts from nothing, the second from the first
    pipeline::JournalSink sink(*opened.value());
    MapBuilder b(map, &sink, c, by_appearance);
    const uint32_t run = static_cast<uint32_t>(session) * 1000;
    if (session == 1) {
      for (uint32_t a = 1; a <= 5; ++a) {
        b.odometry(a, {0.5 * a, 0, 0, 0});
        b.scene_change(viewed({run + a}, a), Reason::Appeared);
      }
      b.mark("end of corridor", viewed({run + 5}, 6));
    } else {
      b.scene_change(viewed({run + 50}, 1), Reason::Appeared);  // new ground
      b.scene_change(viewed({run + 2}, 2), Reason::Appeared);   // converge on key scene 2
      b.scene_change(viewed({run + 3}, 3), Reason::Appeared);   // follow
      b.scene_change(viewed({run + 60}, 4), Reason::Appeared);  // diverge after 3
      b.stop(viewed({run + 61}, 5));
    }
    CHECK_FALSE(sink.stalled());
    REQUIRE(opened.value()->close().ok());
    expected = map;
  }
  mapstore::Map on_disk;
  mapstore::ReadReport r;
  REQUIRE(mapstore::read_map(path, on_disk, r).ok());
  CHECK(on_disk == expected);
  CHECK(expected.locations.size() == 2);
  CHECK(expected.place("end of corridor") != nullptr);
  CHECK(mapstore::check_map(path).status.ok());
  std::filesystem::remove_all(dir);
}

// ---------------------------------------------------------------- the Teacher on rendered worlds

namespace {

// Half the shipped camera's resolution keeps these tests quick; the
// intrinsics scale with it (pixel centres at integers: c' = (c + 0.5) / 2 - 0.5).
pipeline::CameraModel half_camera() {
  pipeline::CameraModel cam;
  cam.width /= 2;
  cam.height /= 2;
  cam.K = cv::Matx33d(cam.K(0, 0) / 2, 0, (cam.K(0, 2) + 0.5) / 2 - 0.5, 0, cam.K(1, 1) / 2, (cam.K(1, 2) + 0.5) / 2 - 0.5,
                      0, 0, 1);
  return cam;
}

sim::World world(const char* name) {
  auto w = sim::load_world(std::string(NAVD_SOURCE_DIR) + "/tools/nomad-sim/worlds/" + name + ".yaml");
  REQUIRE(w.ok());
  return *w;
}

struct Drive {
  double x0 = 0.3, y = 0.0, heading = 0.0, step_m = 0.03;
  int frames = 150;
};

// Allocations in frames that recorded no key scene (and followed one that
// did not: the selector's history then holds no recorded scene's copy).
struct Allocations {
  int frames = 0;
  uint64_t count = 0;
};

struct Run {
  double ms_per_frame = 0.0;
  Allocations tracking;   // frames that only tracked
  Allocations searching;  // frames that also searched for markers and found none
  Allocations acquiring;  // frames that took new markers
  Allocations recording;  // frames that recorded a key scene, or followed one
  int acquired = 0;       // markers taken in those
  std::size_t past_reserve = 0;  // TeachStep::past_reserve after the last frame
  int past_reserve_began = 0;    // frames that said it began
  int servoable_frames = 0;
  std::set<uint32_t> ids_seen;
};

// Drives straight along `d` with perfect odometry, teaching every frame.
Run drive(pipeline::Teacher& t, sim::Renderer& r, const pipeline::CameraModel& cam, const Drive& d, bool count = false) {
  Run run;
  cv::Mat bgr(cam.height, cam.width, CV_8UC3), grey(cam.height, cam.width, CV_8UC1);
  double total_ms = 0;
  bool last_recorded = true;
  for (int f = 0; f < d.frames; ++f) {
    const double x = d.x0 + d.step_m * f * std::cos(d.heading), y = d.y + d.step_m * f * std::sin(d.heading);
    r.render(sim::camera_pose(cam, x, y, d.heading), bgr);
    cv::cvtColor(bgr, grey, cv::COLOR_BGR2GRAY);
    pipeline::TeachFrame frame;
    frame.seq = static_cast<uint64_t>(f + 1);
    frame.stamp_s = f / 15.0;
    frame.pose = {x, y, d.heading, d.heading};
    // Warm: the first frames size every buffer; then count.
    const bool counting = count && f > 20 && !last_recorded && testutil::alloc_counting_available();
    uint64_t n = 0;
    const auto t0 = std::chrono::steady_clock::now();
    const pipeline::TeachStep* step = nullptr;
    {
      testutil::CountAllocations c;
      step = &t.step(grey, bgr, frame);
      n = c.count();
    }
    total_ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    if (counting && step->recorded.empty()) {
      Allocations& a = step->acquired > 0 ? run.acquiring : step->searched ? run.searching : run.tracking;
      a.count += n;
      ++a.frames;
      run.acquired += step->acquired;
    } else if (count && f > 20 && testutil::alloc_counting_available()) {
      run.recording.count += n;
      ++run.recording.frames;
    }
    last_recorded = !step->recorded.empty();
    run.past_reserve = step->past_reserve;
    run.past_reserve_began += step->past_reserve_began;
    run.servoable_frames += step->servoable;
    for (const auto& m : step->scene->markers) run.ids_seen.insert(m.id);
  }
  run.ms_per_frame = total_ms / d.frames;
  return run;
}

}  // namespace

TEST_CASE("teacher on a rendered corridor drive: key scenes at marker events, servoable, ids kept, depths true") {
  const sim::World w = world("corridor");
  const pipeline::CameraModel cam = half_camera();
  sim::Renderer r(w, cam);
  mapstore::Map map;
  pipeline::Teacher t(map, nullptr, cam);
  const Run run = drive(t, r, cam, {});
  t.stop();
  MESSAGE("corridor 4.5 m at 320x240: " << map.key_scenes.size() << " key scenes, " << run.ms_per_frame
                                        << " ms per frame");
  REQUIRE(map.sequences.size() == 1);
  const auto& seq = map.sequences[0].key_scenes;
  REQUIRE(seq.size() >= 3);
  CHECK(map.key_scene(seq.front())->reason == mapstore::Reason::Start);
  CHECK(map.key_scene(seq.back())->reason == mapstore::Reason::End);
  for (std::size_t i = 1; i + 1 < seq.size(); ++i) {
    const auto why = map.key_scene(seq[i])->reason;
    CHECK((why == mapstore::Reason::Appeared || why == mapstore::Reason::Disappeared));
  }
  CHECK(run.servoable_frames > 140);
  int servoable = 0;
  std::size_t markers = 0;
  for (const auto& k : map.key_scenes) {
    servoable += k.servoable;
    markers += k.markers.size();
    std::set<uint32_t> ids;
    for (const auto& m : k.markers) CHECK(ids.insert(m.id).second);
  }
  CHECK(servoable >= static_cast<int>(map.key_scenes.size()) - 1);
  MESSAGE("markers per key scene " << static_cast<double>(markers) / map.key_scenes.size());

  // Depths against the truth: the key scene camera's distance along its axis
  // to the world point its pixel sees.
  int known = 0, good = 0;
  for (const auto& k : map.key_scenes) {
    const auto pose = sim::camera_pose(cam, k.pose.x_m, k.pose.y_m, k.pose.turret_rad);
    for (const auto& m : k.markers) {
      if (!m.depth.known || m.kind == mapstore::MarkerKind::Rectangle) continue;
      const cv::Point2d centre((m.corners[0].x + m.corners[2].x) / 2, (m.corners[0].y + m.corners[2].y) / 2);
      const auto p = r.backproject(pose, centre);
      if (!p) continue;
      const cv::Vec3d d = cv::Vec3d(p->x, p->y, p->z) - pose.position;
      const cv::Vec3d axis(pose.R_wc(0, 2), pose.R_wc(1, 2), pose.R_wc(2, 2));  // level camera: horizontal
      const double truth = d.dot(axis), height = p->z - pose.position[2];
      ++known;
      const double sd = std::sqrt(m.depth.depth_var);
      good += std::abs(m.depth.depth_m - truth) < std::max(3 * sd, 0.05 * truth) &&
              std::abs(m.depth.height_m - height) < 0.1 * truth;
    }
  }
  MESSAGE("point markers with a depth: " << known << ", within 3 sigma (or 5%) of the truth: " << good);
  CHECK(known >= 10);
  CHECK(good >= known * 9 / 10);
}

TEST_CASE("teacher: MARK records every marker tracked in the frame, also those the appearance hysteresis has not confirmed yet") {
  // A place marked just after markers were taken (here: the run's start,
  // when none is confirmed yet) must still be a key scene the robot can
  // servo to: the hysteresis filters flicker, not an operator's mark.
  const sim::World w = world("corridor");
  const pipeline::CameraModel cam = half_camera();
  sim::Renderer r(w, cam);
  mapstore::Map map;
  pipeline::Teacher t(map, nullptr, cam);
  cv::Mat bgr(cam.height, cam.width, CV_8UC3), grey(cam.height, cam.width, CV_8UC1);
  std::size_t tracked = 0;
  for (int f = 0; f < 3; ++f) {
    const double x = 0.3 + 0.03 * f;
    r.render(sim::camera_pose(cam, x, 0.0, 0.0), bgr);
    cv::cvtColor(bgr, grey, cv::COLOR_BGR2GRAY);
    pipeline::TeachFrame frame;
    frame.seq = static_cast<uint64_t>(f + 1);
    frame.stamp_s = f / 15.0;
    frame.pose = {x, 0.0, 0.0, 0.0};
    const pipeline::TeachStep& step = t.step(grey, bgr, frame);
    tracked = 0;
    for (const auto& m : step.scene->markers) tracked += m.state.tracked;
  }
  REQUIRE(tracked >= 3);
  REQUIRE(t.current().scene.markers.size() < tracked);
  t.mark("just started");
  REQUIRE(map.places.size() == 1);
  const mapstore::KeyScene* k = map.key_scene(map.places[0].key_scene);
  REQUIRE(k != nullptr);
  CHECK(k->markers.size() == tracked);
  CHECK(k->servoable);
}

TEST_CASE("teach depth: two sightings of a point meet in the floor plane; too little baseline or parallax is unknown") {
  // A point 3 m ahead and 1 m left of the origin, 0.5 m above the cameras.
  const cv::Point3d p(3.0, 1.0, 0.5);
  const auto level_of = [&](const pipeline::FloorCamera& c) {
    const double dx = p.x - c.x_m, dy = p.y - c.y_m, ch = std::cos(c.heading_rad), sh = std::sin(c.heading_rad);
    const double forward = dx * ch + dy * sh, right = dx * sh - dy * ch;
    return cv::Point2d(right / forward, -p.z / forward);
  };
  const pipeline::FloorCamera a = pipeline::floor_camera({-0.12, 0.0, 0.0, 0.0}, 0.12);
  CHECK(a.x_m == doctest::Approx(0.0));
  const pipeline::FloorCamera b{1.0, 0.0, 0.2};  // 1 m on, turned 0.2 rad left
  const auto d = pipeline::triangulate(a, level_of(a), b, level_of(b), 520.0);
  REQUIRE(d.known);
  const double forward_b = 2.0 * std::cos(0.2) + 1.0 * std::sin(0.2);
  CHECK(d.depth_m == doctest::Approx(forward_b).epsilon(1e-4));
  CHECK(d.height_m == doctest::Approx(0.5).epsilon(1e-4));
  CHECK(d.depth_var > 0.0f);
  CHECK(std::sqrt(d.depth_var) < 0.05 * d.depth_m);
  // Farther travel, smaller variance.
  const pipeline::FloorCamera c{2.0, 0.0, 0.2};
  const auto far = pipeline::triangulate(a, level_of(a), c, level_of(c), 520.0);
  REQUIRE(far.known);
  // The depth along c's axis shrinks too: compare relative spreads.
  CHECK(std::sqrt(far.depth_var) / far.depth_m < std::sqrt(d.depth_var) / d.depth_m);
  // 5 cm of travel: below the baseline.
  const pipeline::FloorCamera near{0.05, 0.0, 0.0};
  CHECK_FALSE(pipeline::triangulate(a, level_of(a), near, level_of(near), 520.0).known);
  // A point straight ahead along the motion: no parallax.
  const cv::Point2d ahead(0.0, -0.1);
  CHECK_FALSE(pipeline::triangulate(a, ahead, pipeline::FloorCamera{1.0, 0.0, 0.0}, ahead, 520.0).known);
}

// Textured walls: SSD patches.
constexpr const char* kPatchWorld = R"(%YAML:1.0
name: walls
ceiling_height: 2.6
start: { x: 0.0, y: 0.0, heading_deg: 0.0 }
floor: { pattern: checker, colour: [95, 100, 105], colour2: [120, 125, 130], scale_m: 1.0 }
ceiling: { colour: [215, 215, 210] }
walls:
  - { name: north, from: [-1.0, 1.2], to: [12.0, 1.2], surface: { pattern: noise, colour: [165, 175, 180], scale_m: 1.5 } }
  - { name: south, from: [-1.0, -1.2], to: [12.0, -1.2], surface: { pattern: noise, colour: [160, 170, 175], scale_m: 1.5 } }
  - { name: end, from: [12.0, -1.2], to: [12.0, 1.2], surface: { pattern: noise, colour: [150, 160, 165], scale_m: 1.5 } }
  - { name: west, from: [-1.0, 1.2], to: [-1.0, -1.2], surface: { colour: [150, 150, 150] } }
)";

TEST_CASE("teacher: once warm, frames between key scenes allocate nothing beyond the image pyramid") {
  if (!testutil::alloc_counting_available()) return;
  const auto path = std::filesystem::temp_directory_path() / ("navd-walls-" + std::to_string(::getpid()) + ".yaml");
  std::ofstream(path) << kPatchWorld;
  auto loaded = sim::load_world(path.string());
  std::filesystem::remove(path);
  REQUIRE(loaded.ok());
  const sim::World w = *loaded;
  const pipeline::CameraModel cam = half_camera();
  sim::Renderer r(w, cam);
  // What ImagePyramid::build allocates per frame on its own (cv::pyrDown's
  // buffers; ssd_tracker.cpp): the Teacher's frames may allocate only that.
  cv::Mat grey(cam.height, cam.width, CV_8UC1);
  r.render(sim::camera_pose(cam, 1.0, 0.0, 0.0), grey);
  pipeline::ImagePyramid pyramid;
  pyramid.build(grey, pipeline::SsdTrackerConfig{}.levels);
  uint64_t per_build = 0;
  {
    testutil::CountAllocations c;
    pyramid.build(grey, pipeline::SsdTrackerConfig{}.levels);
    per_build = c.count();
  }
  // Rectangles are the finder's and RectangleTracker's (the finder allocates
  // on windows of a new size): point markers only here.
  pipeline::TeacherConfig config;
  config.max_rectangles = config.max_colour_patches = 0;
  // Search the empty cells on every frame, so that frames which search and
  // take nothing (every slot full, or nothing clear of the tracked) count too.
  config.refill_below = config.max_patches + 1;
  mapstore::Map map;
  pipeline::Teacher t(map, nullptr, cam, config);
  const Run run = drive(t, r, cam, {.frames = 120}, true);
  MESSAGE("pyramid build " << per_build << " per frame; teacher: tracking " << run.tracking.count << " in "
                           << run.tracking.frames << " frames, searching " << run.searching.count << " in "
                           << run.searching.frames << " frames, acquiring " << run.acquiring.count << " in "
                           << run.acquiring.frames << " frames (" << run.acquired << " markers)");
  REQUIRE(run.tracking.frames > 20);
  CHECK(run.tracking.count == per_build * static_cast<uint64_t>(run.tracking.frames));
  REQUIRE(run.searching.frames > 5);
  CHECK(run.searching.count == per_build * static_cast<uint64_t>(run.searching.frames));
}

namespace {

// A scene of a rectangle (100) and point markers 1..points tracked
// throughout, with a noise thumbnail; `colour` of them colour patches.
ViewedScene points_scene(int points, int colour = 0) {
  ViewedScene v = viewed({100});
  for (int id = 1; id <= points; ++id) {
    pipeline::Marker m;
    m.id = static_cast<uint32_t>(id);
    if (id <= colour) {
      m.kind = pipeline::MarkerKind::ColourPatch;
      m.descriptor.hs_histogram = cv::Mat(30, 32, CV_32F, cv::Scalar(1.0f / 960.0f));
    } else {
      m.kind = pipeline::MarkerKind::SsdPatch;
      m.descriptor.patch = cv::Mat(21, 21, CV_32F, cv::Scalar(0.25f * static_cast<float>(id)));
    }
    m.state = {{20.0f * static_cast<float>(id), 30.0f}, 21.0f, 0.0f, {}, 1.0f, true};
    v.scene.markers.push_back(m);
  }
  v.thumbnail = cv::Mat(48, 64, CV_8UC1);
  cv::randu(v.thumbnail, 0, 255);
  return v;
}

// Key scenes of `v` every 0.5 m with 3 odometry samples between; the
// allocations of each scene change after the first, and past_reserve after each.
struct Recorded {
  std::vector<uint64_t> allocations;
  std::vector<std::size_t> past;
};
Recorded record_run(MapBuilder& b, ViewedScene v, int key_scenes) {
  Recorded r;
  for (int i = 0; i < key_scenes; ++i) {
    for (int step = 1; step <= 3; ++step) b.odometry(i + 0.3 * step, {0.5 * i + 0.15 * step, 0.0, 0.0, 0.0});
    v.frame_seq = static_cast<uint64_t>(i);
    v.file.clear();  // navd's camera frames have no file name
    testutil::CountAllocations count;
    b.scene_change(v, i == 0 ? mapstore::Reason::Start : mapstore::Reason::Appeared);
    if (i > 0) r.allocations.push_back(count.count());
    r.past.push_back(b.past_reserve());
  }
  return r;
}

pipeline::Equivalence never(const Scene&, const Scene&) { return {}; }

}  // namespace

// Recording in the tracking loop: once a run's first key scene reserved the
// lists, a key scene takes its storage from what the builder made ahead
// (markers list, thumbnail pixels and coded bytes, trail, the builder's copy
// of its scene, new markers' descriptors) and shares the descriptors of
// markers seen before: nothing is allocated, every time.
TEST_CASE("map builder: once warm, recording a key scene allocates nothing, and a marker seen again shares its descriptor") {
  constexpr int kPoints = 4;
  mapstore::Map map;
  MapBuilder b(map, nullptr, {}, never);
  const Recorded r = record_run(b, points_scene(kPoints, 1), 40);
  REQUIRE(map.key_scenes.size() == 40);
  CHECK(map.sequences[0].trails.back().size() == 3);
  CHECK(b.past_reserve() == 0);
  const auto& first = map.key_scenes.front().markers;
  const auto& last = map.key_scenes.back().markers;
  CHECK(last[1].shared_descriptor);
  CHECK(last[1].patch == first[1].patch);
  CHECK(last[1].colour.histogram.shares(first[1].colour.histogram));  // marker 1: a colour patch
  CHECK(last[2].patch.pixels.shares(first[2].patch.pixels));
  CHECK(last[2].patch.pixels.size() == 21u * 21u);
  if (!testutil::alloc_counting_available()) return;
  for (const uint64_t n : r.allocations) CHECK(n == 0);
}

// Past the storage made ahead recording allocates in the tracking loop as
// before: each key scene so is counted (TeachStep::past_reserve, navd's
// note), and the map is the same as with room enough.
TEST_CASE("map builder: a key scene past any reserve bound is counted, and recorded whole") {
  const ViewedScene v = points_scene(4, 1);
  mapstore::Map ample;
  {
    MapBuilder b(ample, nullptr, {}, never);
    CHECK(record_run(b, v, 8).past == std::vector<std::size_t>(8, 0));
  }
  struct Bound {
    const char* what;
    void (*set)(pipeline::TeachConfig&);
    std::vector<std::size_t> past;
  };
  const Bound bounds[] = {
      // The first three fit; each one after is past the room.
      {"key scenes", [](pipeline::TeachConfig& c) { c.reserve_key_scenes = 3; }, {0, 0, 0, 1, 2, 3, 4, 5}},
      // Five markers in every key scene.
      {"markers", [](pipeline::TeachConfig& c) { c.reserve_markers = 4; }, {1, 2, 3, 4, 5, 6, 7, 8}},
      // Three samples from the second key scene on (the first has no trail).
      {"trail", [](pipeline::TeachConfig& c) { c.reserve_trail_samples = 2; }, {0, 1, 2, 3, 4, 5, 6, 7}},
      // New markers only in the first key scene.
      {"templates", [](pipeline::TeachConfig& c) { c.reserve_new_patches = 0.0; }, {1, 1, 1, 1, 1, 1, 1, 1}},
      {"histograms", [](pipeline::TeachConfig& c) { c.reserve_histogram_bins = 10; }, {1, 1, 1, 1, 1, 1, 1, 1}},
      // A noise thumbnail codes to more than a fifth of its size.
      {"thumbnail codes", [](pipeline::TeachConfig& c) { c.thumbnail_quality = 100; }, {1, 2, 3, 4, 5, 6, 7, 8}},
  };
  for (const Bound& bound : bounds) {
    CAPTURE(bound.what);
    pipeline::TeachConfig c;
    bound.set(c);
    mapstore::Map map;
    MapBuilder b(map, nullptr, c, never);
    CHECK(record_run(b, v, 8).past == bound.past);
    if (c.thumbnail_quality == pipeline::TeachConfig{}.thumbnail_quality) CHECK(map == ample);
    else CHECK(map.key_scenes.size() == ample.key_scenes.size());
  }
}

TEST_CASE("teacher on the rendered corridor: once warm, no frame allocates, those that record a key scene included") {
  if (!testutil::alloc_counting_available()) return;
  const sim::World w = world("corridor");
  const pipeline::CameraModel cam = half_camera();
  sim::Renderer r(w, cam);
  mapstore::Map map;
  pipeline::Teacher t(map, nullptr, cam);
  const Run run = drive(t, r, cam, {.frames = 120}, true);
  MESSAGE("corridor: tracking " << run.tracking.count << " in " << run.tracking.frames << " frames, searching "
                                << run.searching.count << " in " << run.searching.frames << " frames, acquiring "
                                << run.acquiring.count << " in " << run.acquiring.frames << " frames ("
                                << run.acquired << " markers), recording " << run.recording.count << " in "
                                << run.recording.frames << " frames");
  REQUIRE(run.tracking.frames > 0);
  REQUIRE(run.acquiring.frames > 0);
  REQUIRE(run.recording.frames > 3);
  CHECK(run.tracking.count == 0);
  CHECK(run.searching.count == 0);
  CHECK(run.acquiring.count == 0);
  CHECK(run.recording.count == 0);
  CHECK(run.past_reserve == 0);
}

// The Teacher's own descriptors for new markers: with none made ahead each
// new marker's is allocated in the loop, counted in TeachStep::past_reserve
// and said once; what is taught is the same.
TEST_CASE("teacher: new markers' descriptors past its pools are counted, said once, and taught the same") {
  const sim::World w = world("corridor");
  const pipeline::CameraModel cam = half_camera();
  sim::Renderer r(w, cam);
  mapstore::Map ample, scant;
  pipeline::Teacher a(ample, nullptr, cam);
  const Run with_room = drive(a, r, cam, {.frames = 80});
  pipeline::TeacherConfig c;
  c.teach.reserve_new_patches = 0.0;
  c.teach.reserve_new_colour_patches = 0.0;
  pipeline::Teacher s(scant, nullptr, cam, c);
  const Run without = drive(s, r, cam, {.frames = 80});
  CHECK(with_room.past_reserve == 0);
  CHECK(with_room.past_reserve_began == 0);
  std::set<uint32_t> point_markers;  // every one was new once, and took a descriptor
  for (const auto& k : scant.key_scenes)
    for (const auto& m : k.markers)
      if (m.kind != mapstore::MarkerKind::Rectangle) point_markers.insert(m.id);
  REQUIRE(!point_markers.empty());
  CHECK(without.past_reserve >= point_markers.size());
  CHECK(without.past_reserve_began == 1);
  CHECK(scant == ample);
  CHECK(ample.key_scenes.size() > 3);
}

// ---------------------------------------------------------------- the guide's routes

namespace {

// The operator beside the robot: confirms a proposed convergence when the
// robot truly stands near the candidate key scene (by the simulator's truth
// of the robot and the candidate's odometry, which is exact here), else
// rejects it.
struct Operator {
  double near_m = 1.5;
  int confirmed = 0, rejected = 0;
  // Each session's odometry starts at zero where its route starts: key
  // scenes from `second_session` on are offset by that route's start.
  uint32_t second_session = UINT32_MAX;
  cv::Point2d second_start;
  cv::Point2d world(const mapstore::KeyScene& k) const {
    const cv::Point2d p(k.pose.x_m, k.pose.y_m);
    return k.id >= second_session ? p + second_start : p;
  }
};

struct RouteRun {
  int frames = 0;
  double seconds = 0.0;  // of teaching, wall clock
  double route_m = 0.0;
  std::vector<std::pair<std::string, cv::Point2d>> marks;  // each MARK and where the robot truly stood
};

// Teaches one route of `w` with the guide in SimLoop (colour frames at
// `hz`), pressing MARK where the guide does, STOP at the end.
RouteRun teach_route(pipeline::Teacher& t, const sim::World& w, const std::string& name,
                     const pipeline::CameraModel& cam, double hz, Operator& op) {
  const sim::Route* route = w.route(name);
  REQUIRE(route != nullptr);
  sim::SimLoopConfig c;
  c.robot.start_x_m = route->start_x;
  c.robot.start_y_m = route->start_y;
  c.robot.start_heading_rad = route->start_heading_rad;
  c.camera_hz = hz;
  c.colour = true;
  sim::SimLoop loop(w, cam, c);
  sim::Guide guide(*route, c.driver);
  RouteRun run;
  std::string mark;
  std::optional<mapstore::Pose> last;
  const auto answer = [&](const pipeline::TeachStep& s) {
    if (!s.proposal) return;
    const mapstore::KeyScene* k = t.map().key_scene(s.proposal->candidate);
    REQUIRE(k != nullptr);
    const sim::Truth truth = loop.truth().robot;
    const cv::Point2d at = op.world(*k);
    if (std::hypot(at.x - truth.x_m, at.y - truth.y_m) < op.near_m) {
      ++op.confirmed;
      t.confirm();
    } else {
      ++op.rejected;
      t.reject();
    }
  };
  bool done = false;
  while (!done && loop.t() < 900) {
    loop.step();
    if (loop.servo_tick()) {
      const sim::Truth r = loop.truth().robot;
      const sim::GuideCommand g = guide.update(r.x_m, r.y_m, r.steer_rad, r.turret_rad, loop.t());
      loop.command(g.trans_mps, g.steer_radps, g.turret_radps);
      if (!g.mark.empty()) mark = g.mark;
      done = g.done;
    }
    if (!loop.frame_ready()) continue;
    const fio::RobotState& odo = loop.odometry();
    pipeline::TeachFrame f;
    f.seq = loop.frame_seq();
    f.stamp_s = static_cast<double>(loop.frame_stamp_ns()) * 1e-9;
    f.pose = {odo.x_m, odo.y_m, odo.steer_rad, odo.turret_rad};
    if (last) run.route_m += std::hypot(f.pose.x_m - last->x_m, f.pose.y_m - last->y_m);
    last = f.pose;
    const auto t0 = std::chrono::steady_clock::now();
    answer(t.step(loop.grey(), loop.bgr(), f));
    if (!mark.empty()) {
      const sim::Truth r = loop.truth().robot;
      run.marks.emplace_back(mark, cv::Point2d(r.x_m, r.y_m));
      answer(t.mark(mark));
      mark.clear();
    }
    run.seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    ++run.frames;
  }
  CHECK(done);
  t.stop();
  return run;
}

pipeline::TeacherConfig at_rate(double hz) {
  pipeline::TeacherConfig c;
  // Half a second of tracking before a marker appears, as at 15 fps.
  c.teach.appear_frames = std::max(2, static_cast<int>(std::lround(hz / 2)));
  c.teach.disappear_frames = std::max(2, static_cast<int>(std::lround(hz / 5)));
  return c;
}

}  // namespace

TEST_CASE("teaching the corridor's route: one sequence, every key scene at a marker event, start, MARK or end") {
  const sim::World w = world("corridor");
  const pipeline::CameraModel cam = half_camera();
  constexpr double kHz = 5.0;
  mapstore::Map map;
  pipeline::Teacher t(map, nullptr, cam, at_rate(kHz));
  Operator op;
  const RouteRun run = teach_route(t, w, "main", cam, kHz, op);
  std::size_t markers = 0;
  for (const auto& k : map.key_scenes) markers += k.markers.size();
  MESSAGE("corridor route: " << run.frames << " frames at " << kHz << " fps, 320x240, " << run.route_m << " m; "
                             << map.key_scenes.size() << " key scenes, " << map.key_scenes.size() / run.route_m
                             << " per m, " << static_cast<double>(markers) / map.key_scenes.size()
                             << " markers each; " << 1000 * run.seconds / run.frames << " ms per frame");
  REQUIRE(map.sequences.size() == 1);
  CHECK(map.locations.empty());
  const auto& seq = map.sequences[0].key_scenes;
  CHECK(seq.size() == map.key_scenes.size());
  CHECK(map.key_scene(seq.front())->reason == mapstore::Reason::Start);
  CHECK(map.key_scene(seq.back())->reason == mapstore::Reason::End);
  int marks = 0, servoable = 0;
  for (const auto& k : map.key_scenes) {
    CHECK(k.reason != mapstore::Reason::Junction);
    marks += k.reason == mapstore::Reason::Mark;
    servoable += k.servoable;
  }
  CHECK(marks == 3);
  CHECK(map.places.size() == 3);
  CHECK(servoable >= static_cast<int>(0.9 * map.key_scenes.size()));
  CHECK(op.confirmed == 0);  // nothing is proposed on a route that never comes back
}

namespace {

std::string describe(const mapstore::Map& map) {
  std::ostringstream s;
  s << map.key_scenes.size() << " key scenes; sequences:";
  for (const auto& q : map.sequences)
    s << " S" << q.id << "(" << q.key_scenes.front() << ".." << q.key_scenes.back() << ", " << q.key_scenes.size() << ")";
  s << "; locations (odometry of each session):";
  for (const auto& l : map.locations) {
    s << " L" << l.id << " " << mapstore::name(l.kind) << " {";
    for (uint32_t k : l.key_scenes) {
      const auto* ks = map.key_scene(k);
      s << " " << k << "@(" << std::fixed << std::setprecision(2) << ks->pose.x_m << "," << ks->pose.y_m << ")";
    }
    s << " }";
  }
  return s.str();
}

// The largest distance between a place's key scene (in the world) and where
// the robot truly stood when its MARK was pressed, over the run's MARKs
// (each name's last).
double place_offset_max_m(const mapstore::Map& map, const Operator& op, const RouteRun& run) {
  double worst = 0.0;
  for (const auto& [name, at] : run.marks) {
    const auto* p = map.place(name);
    REQUIRE(p != nullptr);
    const cv::Point2d k = op.world(*map.key_scene(p->key_scene));
    worst = std::max(worst, std::hypot(k.x - at.x, k.y - at.y));
  }
  return worst;
}

// Key scene k starts a spur: a sequence whose next key scene is a MARK's.
bool spur_base(const mapstore::Map& map, uint32_t k) {
  for (const auto& s : map.sequences)
    if (s.key_scenes.size() >= 2 && s.key_scenes[0] == k && map.key_scene(s.key_scenes[1])->reason == mapstore::Reason::Mark)
      return true;
  return false;
}

// The sequences holding key scene k.
std::vector<uint32_t> sequences_of(const mapstore::Map& map, uint32_t k) {
  std::vector<uint32_t> out;
  for (const auto& s : map.sequences)
    if (std::find(s.key_scenes.begin(), s.key_scenes.end(), k) != s.key_scenes.end()) out.push_back(s.id);
  return out;
}

}  // namespace

namespace {

// A location of `kind` (or both) whose key scenes all lie within `within_m`
// of `at` in the world.
const mapstore::Location* location_near(const mapstore::Map& map, const Operator& op, mapstore::LocationKind kind,
                                        cv::Point2d at, double within_m) {
  for (const auto& l : map.locations) {
    if (l.kind != kind && l.kind != mapstore::LocationKind::Both) continue;
    bool all = true;
    for (uint32_t k : l.key_scenes) {
      const cv::Point2d p = op.world(*map.key_scene(k));
      all = all && std::hypot(p.x - at.x, p.y - at.y) < within_m;
    }
    if (all) return &l;
  }
  return nullptr;
}

}  // namespace

namespace {

constexpr double kLoopHz = 4.0;

// building_loop's loop route taught once in a first session, shared by the
// tests that teach a second session onto it.
struct TaughtLoop {
  mapstore::Map map;
  Operator op;
  RouteRun run;
};

const TaughtLoop& taught_loop() {
  static const TaughtLoop taught = [] {
    TaughtLoop t;
    const sim::World w = world("building_loop");
    const pipeline::CameraModel cam = half_camera();
    pipeline::Teacher teacher(t.map, nullptr, cam, at_rate(kLoopHz));
    t.run = teach_route(teacher, w, "loop", cam, kLoopHz, t.op);
    return t;
  }();
  return taught;
}

int count_kind(const mapstore::Map& map, mapstore::LocationKind kind) {
  return static_cast<int>(std::count_if(map.locations.begin(), map.locations.end(), [kind](const mapstore::Location& l) {
    return l.kind == kind || l.kind == mapstore::LocationKind::Both;
  }));
}

}  // namespace

TEST_CASE("teaching building_loop: the loop converges at its start once confirmed; the shortcut diverges from it and converges on it again") {
  const sim::World w = world("building_loop");
  const pipeline::CameraModel cam = half_camera();
  constexpr double kHz = kLoopHz;
  mapstore::Map map = taught_loop().map;
  {
    const Operator& op = taught_loop().op;
    const RouteRun& run = taught_loop().run;
    MESSAGE("loop: " << run.frames << " frames, " << run.route_m << " m, " << 1000 * run.seconds / run.frames
                     << " ms per frame; operator confirmed " << op.confirmed << ", rejected " << op.rejected << "; "
                     << describe(map));
    CHECK(op.confirmed >= 1);
    CHECK(map.places.size() == 5);
    // home is marked on the loop's first metres, followed again: a key scene
    // where MARK was pressed, like the others.
    CHECK(run.marks.size() == 5);
    CHECK(place_offset_max_m(map, op, run) < 0.05);
    // The first convergence joins a key scene of the loop's first metres with
    // one recorded on coming back, at the same place.
    REQUIRE_FALSE(map.locations.empty());
    const mapstore::Location& l = map.locations[0];
    CHECK(l.kind != mapstore::LocationKind::Divergence);
    REQUIRE(l.key_scenes.size() == 2);
    const auto* a = map.key_scene(l.key_scenes[0]);
    const auto* b = map.key_scene(l.key_scenes[1]);
    CHECK(std::hypot(a->pose.x_m - b->pose.x_m, a->pose.y_m - b->pose.y_m) < 1.0);
    CHECK(std::max(a->pose.x_m, b->pose.x_m) < 3.5);
    CHECK(std::min(a->frame.stamp_s, b->frame.stamp_s) < 30.0);
    CHECK(std::max(a->frame.stamp_s, b->frame.stamp_s) > 100.0);
    // The loop's sequence split at the earlier of the two: it ends one part
    // and starts the other.
    const uint32_t s_i = a->frame.stamp_s < b->frame.stamp_s ? a->id : b->id;
    CHECK(sequences_of(map, s_i).size() >= 2);
    // No location away from the start: the loop's route meets itself only there.
    for (const auto& loc : map.locations)
      for (uint32_t k : loc.key_scenes) CHECK(map.key_scene(k)->pose.x_m < 3.5);
  }
  // A second session on the same map: the shortcut starts on the loop,
  // leaves it north at (8, 0) and joins it again westbound at (8, 12).
  const std::size_t loop_locations = map.locations.size();
  pipeline::Teacher t(map, nullptr, cam, at_rate(kHz));
  Operator op;
  op.second_session = static_cast<uint32_t>(map.key_scenes.size()) + 1;
  op.second_start = {w.route("shortcut")->start_x, w.route("shortcut")->start_y};
  const RouteRun run = teach_route(t, w, "shortcut", cam, kHz, op);
  MESSAGE("shortcut: " << run.frames << " frames, " << run.route_m << " m; operator confirmed " << op.confirmed
                       << ", rejected " << op.rejected << "; " << describe(map));
  CHECK(map.locations.size() > loop_locations);
  // On the loop from its start (3, 0): a convergence there, with the loop.
  const auto* start = location_near(map, op, mapstore::LocationKind::Convergence, {3.0, 0.0}, 1.5);
  CHECK(start != nullptr);
  // Leaving it north at (8, 0): a divergence there.
  CHECK(location_near(map, op, mapstore::LocationKind::Divergence, {8.0, 0.0}, 1.0) != nullptr);
  // Turning west at (8, 12) onto the loop's top corridor: a convergence.
  CHECK(location_near(map, op, mapstore::LocationKind::Convergence, {8.0, 12.0}, 1.0) != nullptr);
  // Nothing joins the middle corridor, which the loop never saw.
  for (const auto& l : map.locations)
    for (uint32_t k : l.key_scenes) {
      const cv::Point2d p = op.world(*map.key_scene(k));
      CHECK_FALSE((std::abs(p.x - 8.0) < 0.5 && p.y > 1.5 && p.y < 10.5));
    }
  CHECK(map.places.size() == 7);
  CHECK(place_offset_max_m(map, op, run) < 0.05);
  // Exactly the expected graph edits: the shortcut's one divergence (at
  // (8, 0)), its two convergences (its start, (8, 12)) and the spur of
  // reading-room, marked at (3, 12) while following the loop; following
  // between them never loses the taught sequence.
  CHECK(count_kind(map, mapstore::LocationKind::Divergence) - count_kind(taught_loop().map, mapstore::LocationKind::Divergence) == 2);
  CHECK(location_near(map, op, mapstore::LocationKind::Divergence, {3.0, 12.0}, 1.0) != nullptr);
  CHECK(op.confirmed == 2);
}

// The loop's corners are turns on the spot: the first session's key scenes
// there hold one or two short-lived patches, which nothing can match. Until
// the builder passed such key scenes and views (neither step nor evidence),
// the second session diverged at the turns and converged again after them.
TEST_CASE("teaching building_loop's loop twice: the second session converges at the start and follows the whole loop") {
  const sim::World w = world("building_loop");
  const pipeline::CameraModel cam = half_camera();
  mapstore::Map map = taught_loop().map;
  const std::size_t first_key_scenes = map.key_scenes.size();
  pipeline::Teacher t(map, nullptr, cam, at_rate(kLoopHz));
  Operator op;
  op.second_session = static_cast<uint32_t>(first_key_scenes) + 1;
  op.second_start = {w.route("loop")->start_x, w.route("loop")->start_y};
  const RouteRun run = teach_route(t, w, "loop", cam, kLoopHz, op);
  const std::size_t recorded = map.key_scenes.size() - first_key_scenes;
  MESSAGE("loop again: " << run.frames << " frames, " << 1000 * run.seconds / run.frames << " ms per frame; "
                         << recorded << " key scenes recorded; operator confirmed " << op.confirmed << ", rejected "
                         << op.rejected << "; " << describe(map));
  // It converges at the start, once...
  CHECK(op.confirmed == 1);
  CHECK(location_near(map, op, mapstore::LocationKind::Convergence, {1.5, 0.0}, 2.5) != nullptr);
  // ... and never leaves the taught loop again: no divergence but at the
  // places, nothing recorded after the convergence but the places, each
  // where MARK was pressed, on a spur from a key scene of the first loop.
  for (const auto& l : map.locations) {
    const auto* before = taught_loop().map.location(l.id);
    if (l.kind == mapstore::LocationKind::Convergence ||
        (before != nullptr && before->kind != mapstore::LocationKind::Convergence))
      continue;
    CHECK(std::any_of(l.key_scenes.begin(), l.key_scenes.end(), [&](uint32_t k) { return spur_base(map, k); }));
  }
  CHECK(t.builder().familiar());
  CHECK(recorded <= 10 + 5);
  CHECK(run.marks.size() == 5);
  CHECK(place_offset_max_m(map, op, run) < 0.05);
  for (const auto& p : map.places) {
    const auto* k = map.key_scene(p.key_scene);
    CHECK(k->reason == mapstore::Reason::Mark);
    CHECK(k->id >= op.second_session);
    const auto* spur = map.sequence(k->sequence);
    REQUIRE(spur != nullptr);
    CHECK(spur->key_scenes.front() < op.second_session);
  }
}

