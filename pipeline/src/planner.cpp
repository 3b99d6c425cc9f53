// Path planning and the greedy fewest-handoff schedule: see pipeline/planner.hpp.
#include "pipeline/planner.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <queue>
#include <tuple>

#include "pipeline/teacher.hpp"

namespace pipeline {

namespace {

double trail_metres(const mapstore::Trail& t, const mapstore::KeyScene& a, const mapstore::KeyScene& b) {
  // The trail's samples start after `a` and end before `b`: close both ends.
  double m = 0.0;
  double x = a.pose.x_m, y = a.pose.y_m;
  for (const auto& s : t) {
    m += std::hypot(s.x_m - x, s.y_m - y);
    x = s.x_m, y = s.y_m;
  }
  return m + std::hypot(b.pose.x_m - x, b.pose.y_m - y);
}

struct Edge {
  uint32_t to = 0;
  uint32_t sequence = 0;
  std::size_t index = 0;
  bool join = false;
  double metres = 0.0;
};

}  // namespace

const char* leg_kind_name(Leg::Kind k) {
  switch (k) {
    case Leg::Servo: return "servo";
    case Leg::Gap: return "gap";
    case Leg::Join: return "join";
  }
  return "?";
}

int Schedule::handoffs() const {
  const auto n = std::count_if(legs.begin(), legs.end(), [](const Leg& l) { return l.kind == Leg::Servo; });
  return n > 0 ? static_cast<int>(n) - 1 : 0;
}

int Schedule::gaps() const {
  return static_cast<int>(std::count_if(legs.begin(), legs.end(), [](const Leg& l) { return l.kind == Leg::Gap; }));
}

Path plan_path(const mapstore::Map& map, uint32_t from, uint32_t to) {
  Path p;
  if (map.key_scene(from) == nullptr) {
    p.refusal = "the current key scene " + std::to_string(from) + " is not in the map";
    return p;
  }
  if (map.key_scene(to) == nullptr) {
    p.refusal = "the goal key scene " + std::to_string(to) + " is not in the map";
    return p;
  }
  std::map<uint32_t, std::vector<Edge>> out;
  for (const auto& s : map.sequences)
    for (std::size_t i = 0; i + 1 < s.key_scenes.size(); ++i) {
      const auto* a = map.key_scene(s.key_scenes[i]);
      const auto* b = map.key_scene(s.key_scenes[i + 1]);
      if (a == nullptr || b == nullptr) continue;
      static const mapstore::Trail kNone;
      const auto& trail = i < s.trails.size() ? s.trails[i] : kNone;
      out[a->id].push_back({b->id, s.id, i, false, trail_metres(trail, *a, *b)});
    }
  for (const auto& l : map.locations)
    for (uint32_t a : l.key_scenes)
      for (uint32_t b : l.key_scenes)
        if (a != b) out[a].push_back({b, 0, 0, true, 0.0});

  // Dijkstra on (metres, steps): ties go to fewer key scenes.
  using Cost = std::pair<double, int>;
  std::map<uint32_t, Cost> best;
  std::map<uint32_t, std::pair<uint32_t, Edge>> came;
  using Item = std::tuple<Cost, uint32_t>;
  std::priority_queue<Item, std::vector<Item>, std::greater<>> open;
  best[from] = {0.0, 0};
  open.push({{0.0, 0}, from});
  while (!open.empty()) {
    const auto [cost, k] = open.top();
    open.pop();
    if (cost > best[k]) continue;
    if (k == to) break;
    for (const Edge& e : out[k]) {
      const Cost c{cost.first + e.metres, cost.second + 1};
      const auto it = best.find(e.to);
      if (it != best.end() && !(c < it->second)) continue;
      best[e.to] = c;
      came[e.to] = {k, e};
      open.push({c, e.to});
    }
  }
  if (best.find(to) == best.end()) {
    p.refusal = "key scene " + std::to_string(to) + " cannot be reached from key scene " + std::to_string(from) +
                " along the taught directions";
    // Nothing leads on from a sequence's last key scene that no location
    // joins: the end of a route, or a teach (a MARK's way back) cut short
    // between its journal records.
    if (out[from].empty())
      p.refusal += ": nothing was taught onward from key scene " + std::to_string(from) +
                   " (the end of a taught route, or a teach cut short there)";
    return p;
  }
  for (uint32_t k = to; k != from; k = came[k].first) {
    const Edge& e = came[k].second;
    PathStep s;
    s.key_scene = k;
    s.sequence = e.sequence;
    s.edge = e.index;
    s.join = e.join;
    s.metres = best[k].first;
    p.steps.push_back(s);
  }
  PathStep start;
  start.key_scene = from;
  p.steps.push_back(start);
  std::reverse(p.steps.begin(), p.steps.end());
  return p;
}

Path plan_path(const mapstore::Map& map, uint32_t from, const std::string& place) {
  const auto* pl = map.place(place);
  if (pl == nullptr) {
    Path p;
    p.refusal = "no place named '" + place + "' in the map";
    return p;
  }
  Path p = plan_path(map, from, pl->key_scene);
  if (!p.ok()) p.refusal = "place '" + place + "': " + p.refusal;
  return p;
}

Scene key_scene_view(const mapstore::KeyScene& k, const std::vector<uint32_t>* ids) {
  Scene s;
  s.frame_seq = k.frame.seq;
  for (const auto& m : k.markers)
    if (ids == nullptr || std::binary_search(ids->begin(), ids->end(), m.id)) s.markers.push_back(from_stored(m));
  return s;
}

namespace {

std::vector<uint32_t> intersect(const std::vector<uint32_t>& a, const std::vector<uint32_t>& b) {
  std::vector<uint32_t> r;
  std::set_intersection(a.begin(), a.end(), b.begin(), b.end(), std::back_inserter(r));
  return r;
}

}  // namespace

Schedule greedy_schedule(const mapstore::Map& map, const Path& path, const SceneConfig& scene) {
  ScheduleConfig c;
  c.scene = scene;
  return greedy_schedule(map, path, c);
}

Schedule greedy_schedule(const mapstore::Map& map, const Path& path, const ScheduleConfig& config) {
  Schedule sch;
  if (!path.ok() || path.steps.size() < 2) return sch;
  const std::size_t n = path.steps.size();
  std::vector<const mapstore::KeyScene*> ks(n);
  std::vector<std::vector<uint32_t>> ids(n);
  for (std::size_t i = 0; i < n; ++i) {
    ks[i] = map.key_scene(path.steps[i].key_scene);
    if (ks[i] == nullptr) continue;
    for (const auto& m : ks[i]->markers)
      if (config.kinds & (1u << static_cast<unsigned>(m.kind))) ids[i].push_back(m.id);
    std::sort(ids[i].begin(), ids[i].end());
    ids[i].erase(std::unique(ids[i].begin(), ids[i].end()), ids[i].end());
  }
  auto valid_at = [&](std::size_t i, const std::vector<uint32_t>& set, int min_markers) {
    return static_cast<int>(set.size()) >= min_markers && supports_servoing(key_scene_view(*ks[i], &set), config.scene);
  };
  // The longest reach from i with sets of at least min_markers: the shared
  // set shrinks as it is carried on, and must stay valid at every key scene
  // it passes.
  auto reach_from = [&](std::size_t i, int min_markers, std::vector<uint32_t>& reach_set) {
    std::vector<uint32_t> set = ids[i];
    std::size_t reach = i;
    if (!valid_at(i, set, min_markers)) return reach;
    for (std::size_t j = i + 1; j < n && !path.steps[j].join; ++j) {
      std::vector<uint32_t> next = intersect(set, ids[j]);
      bool ok = true;
      for (std::size_t k = i; k <= j && ok; ++k) ok = valid_at(k, next, min_markers);
      if (!ok) break;
      set = std::move(next);
      reach = j;
      reach_set = set;
    }
    return reach;
  };
  std::size_t i = 0;
  while (i + 1 < n) {
    if (path.steps[i + 1].join) {
      sch.legs.push_back({Leg::Join, i, i + 1, {}});
      ++i;
      continue;
    }
    std::vector<uint32_t> reach_set;
    std::size_t reach = reach_from(i, std::max(1, config.min_markers), reach_set);
    if (reach == i && config.min_markers > 1) reach = reach_from(i, 1, reach_set);
    if (reach == i) {
      sch.legs.push_back({Leg::Gap, i, i + 1, {}});
      ++i;
    } else {
      sch.legs.push_back({Leg::Servo, i, reach, reach_set});
      i = reach;
    }
  }
  // A path that ends with a gap or a join still converges on the goal's own
  // markers when they support servoing there.
  if (sch.legs.back().kind != Leg::Servo && ks[n - 1] != nullptr) {
    const int need = valid_at(n - 1, ids[n - 1], config.min_markers) ? config.min_markers : 1;
    if (valid_at(n - 1, ids[n - 1], need)) sch.legs.push_back({Leg::Servo, n - 1, n - 1, ids[n - 1]});
  }
  return sch;
}

}  // namespace pipeline
