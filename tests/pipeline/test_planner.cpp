// Planner and greedy schedule: paths over hand-made maps (across locations,
// refusals) and schedules whose fewest-handoff answer is known.
#include <doctest/doctest.h>

#include <initializer_list>
#include <utility>

#include "pipeline/planner.hpp"

namespace {

using mapstore::Map;

// Marker `id` as a 21 px patch square; ids spread over the image so any four
// of them support servoing.
mapstore::Marker marker(uint32_t id) {
  mapstore::Marker m;
  m.id = id;
  const float x = 60.0f + static_cast<float>((id * 97) % 520), y = 60.0f + static_cast<float>((id * id * 37) % 360);
  m.corners = {{{x - 10, y - 10}, {x + 10, y - 10}, {x + 10, y + 10}, {x - 10, y + 10}}};
  return m;
}

void key_scene(Map& map, uint32_t id, uint32_t sequence, double x, std::initializer_list<uint32_t> markers) {
  mapstore::KeyScene k;
  k.id = id;
  k.sequence = sequence;
  k.pose.x_m = x;
  for (uint32_t m : markers) k.markers.push_back(marker(m));
  REQUIRE(map.add_key_scene(k, true, {}) == "");
}

std::vector<uint32_t> ids(const pipeline::Path& p) {
  std::vector<uint32_t> r;
  for (const auto& s : p.steps) r.push_back(s.key_scene);
  return r;
}

}  // namespace

TEST_CASE("planner: a path along one sequence, and refusals") {
  Map map;
  key_scene(map, 1, 1, 0.0, {1, 2, 3, 4});
  key_scene(map, 2, 1, 1.0, {1, 2, 3, 4});
  key_scene(map, 3, 1, 2.5, {1, 2, 3, 4});
  REQUIRE(map.put_place({"door", 3}) == "");
  REQUIRE(map.put_place({"start", 1}) == "");

  const auto p = pipeline::plan_path(map, 1, "door");
  REQUIRE(p.ok());
  CHECK(ids(p) == std::vector<uint32_t>{1, 2, 3});
  CHECK(p.steps.back().metres == doctest::Approx(2.5));
  CHECK(p.steps[2].sequence == 1);
  CHECK(p.steps[2].edge == 1);

  // Taught in one direction only.
  const auto back = pipeline::plan_path(map, 3, "start");
  CHECK_FALSE(back.ok());
  CHECK(back.refusal.find("cannot be reached") != std::string::npos);
  CHECK(back.refusal.find("nothing was taught onward from key scene 3") != std::string::npos);
  // Key scene 1 leads on: its refusal names only the goal.
  CHECK(pipeline::plan_path(map, 2, 1).refusal.find("nothing was taught onward") == std::string::npos);
  CHECK_FALSE(pipeline::plan_path(map, 1, "kitchen").ok());
  CHECK(pipeline::plan_path(map, 1, "kitchen").refusal.find("no place named") != std::string::npos);
  CHECK_FALSE(pipeline::plan_path(map, 99, "door").ok());

  const auto here = pipeline::plan_path(map, 3, "door");
  REQUIRE(here.ok());
  CHECK(ids(here) == std::vector<uint32_t>{3});
  CHECK(pipeline::greedy_schedule(map, here).legs.empty());
}

TEST_CASE("planner: locations join sequences at zero cost; the join is a handoff") {
  Map map;
  key_scene(map, 1, 1, 0.0, {1, 2, 3, 4});
  key_scene(map, 2, 1, 1.0, {1, 2, 3, 4});
  key_scene(map, 3, 1, 2.0, {1, 2, 3, 4});
  key_scene(map, 10, 2, 5.0, {20, 21, 22, 23});
  key_scene(map, 11, 2, 1.0, {20, 21, 22, 23});  // equivalent to 2
  key_scene(map, 12, 2, 1.0, {20, 21, 22, 23});
  REQUIRE(map.put_location({1, mapstore::LocationKind::Both, {2, 11}}) == "");
  REQUIRE(map.put_place({"lab", 12}) == "");
  REQUIRE(map.put_place({"far", 10}) == "");

  const auto p = pipeline::plan_path(map, 1, "lab");
  REQUIRE(p.ok());
  CHECK(ids(p) == std::vector<uint32_t>{1, 2, 11, 12});
  CHECK(p.steps[2].join);
  CHECK(p.steps[2].metres == doctest::Approx(1.0));  // the join costs nothing
  const auto s = pipeline::greedy_schedule(map, p);
  REQUIRE(s.legs.size() == 3);
  CHECK(s.legs[0].kind == pipeline::Leg::Servo);
  CHECK(s.legs[0].to == 1);
  CHECK(s.legs[1].kind == pipeline::Leg::Join);
  CHECK(s.legs[2].kind == pipeline::Leg::Servo);
  CHECK(s.legs[2].markers == std::vector<uint32_t>{20, 21, 22, 23});
  CHECK(s.handoffs() == 1);

  // 10 precedes the join in sequence 2: not reachable from sequence 1.
  CHECK_FALSE(pipeline::plan_path(map, 1, "far").ok());
  // The reverse direction through the location is not taught either.
  REQUIRE(map.put_place({"home", 1}) == "");
  CHECK_FALSE(pipeline::plan_path(map, 12, "home").ok());
}

TEST_CASE("planner: the shorter of two taught routes") {
  Map map;
  // 1 -> 2 -> 4 is 2 m; 1 -> 3 -> 4 (sequence 2 leaves 1 and rejoins at 4) is 6 m.
  key_scene(map, 1, 1, 0.0, {1, 2, 3, 4});
  key_scene(map, 2, 1, 1.0, {1, 2, 3, 4});
  key_scene(map, 4, 1, 2.0, {1, 2, 3, 4});
  mapstore::KeyScene k3;
  k3.id = 3;
  k3.sequence = 2;
  k3.pose.x_m = 4.0;
  REQUIRE(map.add_key_scene(k3, false, {}) == "");
  mapstore::Sequence s2;
  s2.id = 2;
  s2.key_scenes = {1, 3, 4};
  s2.trails = {{}, {}};
  REQUIRE(map.put_sequence(s2) == "");
  REQUIRE(map.put_place({"goal", 4}) == "");
  const auto p = pipeline::plan_path(map, 1, "goal");
  REQUIRE(p.ok());
  CHECK(ids(p) == std::vector<uint32_t>{1, 2, 4});
}

TEST_CASE("schedule: fewest handoffs on hand-made paths") {
  SUBCASE("one set through every key scene: no handoff, the middle ones are via-points") {
    Map map;
    for (uint32_t k = 1; k <= 5; ++k) key_scene(map, k, 1, k, {1, 2, 3, 4, 100 + k});
    REQUIRE(map.put_place({"end", 5}) == "");
    const auto s = pipeline::greedy_schedule(map, pipeline::plan_path(map, 1, "end"));
    REQUIRE(s.legs.size() == 1);
    CHECK(s.legs[0].from == 0);
    CHECK(s.legs[0].to == 4);
    CHECK(s.legs[0].markers == std::vector<uint32_t>{1, 2, 3, 4});
    CHECK(s.handoffs() == 0);
  }
  SUBCASE("overlapping sets: the greedy reach gives the fewest handoffs") {
    Map map;
    // A = {1..4} over 1-3, B = {5..8} over 2-6, C = {9..12} over 5-7.
    key_scene(map, 1, 1, 1, {1, 2, 3, 4});
    key_scene(map, 2, 1, 2, {1, 2, 3, 4, 5, 6, 7, 8});
    key_scene(map, 3, 1, 3, {1, 2, 3, 4, 5, 6, 7, 8});
    key_scene(map, 4, 1, 4, {5, 6, 7, 8});
    key_scene(map, 5, 1, 5, {5, 6, 7, 8, 9, 10, 11, 12});
    key_scene(map, 6, 1, 6, {5, 6, 7, 8, 9, 10, 11, 12});
    key_scene(map, 7, 1, 7, {9, 10, 11, 12});
    REQUIRE(map.put_place({"end", 7}) == "");
    const auto s = pipeline::greedy_schedule(map, pipeline::plan_path(map, 1, "end"));
    REQUIRE(s.legs.size() == 3);
    CHECK(s.legs[0].to == 2);  // A to key scene 3
    CHECK(s.legs[0].markers == std::vector<uint32_t>{1, 2, 3, 4});
    CHECK(s.legs[1].to == 5);  // B from 3 to 6
    CHECK(s.legs[1].markers == std::vector<uint32_t>{5, 6, 7, 8});
    CHECK(s.legs[2].to == 6);
    CHECK(s.handoffs() == 2);
    CHECK(s.gaps() == 0);
  }
  SUBCASE("no set bridges two key scenes: a gap; three shared points are not a valid set") {
    Map map;
    key_scene(map, 1, 1, 1, {1, 2, 3, 4});
    key_scene(map, 2, 1, 2, {1, 2, 3, 4, 5, 6, 7});
    key_scene(map, 3, 1, 3, {5, 6, 7, 8, 9});  // shares only three with 2
    key_scene(map, 4, 1, 4, {8, 9, 10, 11, 12, 13});
    key_scene(map, 5, 1, 5, {10, 11, 12, 13});
    REQUIRE(map.put_place({"end", 5}) == "");
    const auto s = pipeline::greedy_schedule(map, pipeline::plan_path(map, 1, "end"));
    REQUIRE(s.legs.size() == 4);
    CHECK(s.legs[0].kind == pipeline::Leg::Servo);
    CHECK(s.legs[0].to == 1);
    CHECK(s.legs[1].kind == pipeline::Leg::Gap);  // 2 -> 3
    CHECK(s.legs[2].kind == pipeline::Leg::Gap);  // 3 -> 4: shares only 8, 9
    CHECK(s.legs[3].kind == pipeline::Leg::Servo);
    CHECK(s.legs[3].markers == std::vector<uint32_t>{10, 11, 12, 13});
    CHECK(s.gaps() == 2);
    CHECK(s.handoffs() == 1);
  }
  SUBCASE("larger sets are preferred where they reach; kinds the repeater cannot track do not count") {
    Map map;
    key_scene(map, 1, 1, 1, {1, 2, 3, 4, 5, 6});
    key_scene(map, 2, 1, 2, {1, 2, 3, 4, 5, 6});
    key_scene(map, 3, 1, 3, {1, 2, 3, 4});
    key_scene(map, 4, 1, 4, {1, 2, 3, 4});
    REQUIRE(map.put_place({"end", 4}) == "");
    const auto path = pipeline::plan_path(map, 1, "end");
    CHECK(pipeline::greedy_schedule(map, path).legs.size() == 1);
    pipeline::ScheduleConfig six;
    six.min_markers = 6;
    const auto s = pipeline::greedy_schedule(map, path, six);
    REQUIRE(s.legs.size() == 2);
    CHECK(s.legs[0].to == 1);
    CHECK(s.legs[0].markers.size() == 6);
    CHECK(s.legs[1].to == 3);
    CHECK(s.legs[1].markers == std::vector<uint32_t>{1, 2, 3, 4});
    // Marker 1 a rectangle in every key scene: without rectangles the set is
    // three points, no longer valid.
    Map rects = map;
    for (auto& k : rects.key_scenes)
      for (auto& m : k.markers)
        if (m.id == 1) m.kind = mapstore::MarkerKind::Rectangle;
    pipeline::ScheduleConfig points;
    points.kinds = 1u << static_cast<unsigned>(mapstore::MarkerKind::SsdPatch);
    const auto p = pipeline::greedy_schedule(rects, path, points);
    REQUIRE(p.legs.size() == 3);
    CHECK(p.legs[0].markers == std::vector<uint32_t>{2, 3, 4, 5, 6});
    CHECK(p.legs[1].kind == pipeline::Leg::Gap);
    CHECK(p.legs[2].kind == pipeline::Leg::Gap);
  }
  SUBCASE("a set is valid only where C holds on its key-scene states") {
    Map map;
    // Four markers, but collinear in key scene 2: C fails there.
    key_scene(map, 1, 1, 1, {1, 2, 3, 4});
    mapstore::KeyScene k;
    k.id = 2;
    k.sequence = 1;
    k.pose.x_m = 2;
    for (uint32_t id : {1u, 2u, 3u, 4u}) {
      auto m = marker(id);
      const float x = 100.0f + 60.0f * static_cast<float>(id);
      m.corners = {{{x - 10, 190}, {x + 10, 190}, {x + 10, 210}, {x - 10, 210}}};
      k.markers.push_back(m);
    }
    REQUIRE(map.add_key_scene(k, true, {}) == "");
    REQUIRE(map.put_place({"end", 2}) == "");
    const auto s = pipeline::greedy_schedule(map, pipeline::plan_path(map, 1, "end"));
    REQUIRE(s.legs.size() == 1);
    CHECK(s.legs[0].kind == pipeline::Leg::Gap);
  }
}
