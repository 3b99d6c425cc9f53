// The closed loop in simulation: see repeat_run.hpp.
#include "repeat_run.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cerrno>
#include <cstring>
#include <ctime>
#include <deque>
#include <fstream>
#include <numbers>
#include <random>

#include <nlohmann/json.hpp>

#include "camera.hpp"
#include "guide.hpp"
#include "map_store/map_file.hpp"
#include "pipeline/navigator.hpp"
#include "pipeline/predictor.hpp"
#include "sim_loop.hpp"

namespace navbench {

namespace {

FloorPose floor_pose(const sim::SimTruth& t) {
  return {t.camera.position[0], t.camera.position[1], t.robot.turret_rad};
}

sim::SimLoopConfig loop_config(const LoopConfig& c, double x, double y, double heading, uint64_t seed) {
  sim::SimLoopConfig sc;
  sc.robot.start_x_m = x;
  sc.robot.start_y_m = y;
  sc.robot.start_heading_rad = heading;
  sc.robot.odom_noise = c.odom_noise;
  sc.robot.odom_slip = c.odom_slip;
  sc.robot.seed = seed;
  sc.effects.noise_sigma = c.sensor_noise;
  sc.effects.seed = seed + 1000;
  sc.camera_hz = c.camera_hz;
  sc.servo_hz = c.servo_hz;
  sc.colour = true;
  return sc;
}

void trace(const LoopConfig& config, const pipeline::Repeater& rep, double t, const sim::SimTruth& truth,
           const pipeline::VelocityCommand& cmd, std::size_t& traced_events, std::size_t& traced_refusals, double& traced_s,
           bool finished) {
  for (; traced_refusals < rep.refusals().size(); ++traced_refusals) {
    const auto& r = rep.refusals()[traced_refusals];
    std::fprintf(config.trace, "%8.2f  set of leg %zu at key scene %u found %s: refused, %.2f m from the robot by the odometry (%s)\n",
                 r.t_s, r.leg, r.key_scene, r.while_moving ? "while moving" : "by the look-ahead", r.apart_m, r.why);
  }
  const auto& ev = rep.events();
  for (; traced_events < ev.size(); ++traced_events) {
    const auto& e = ev[traced_events];
    std::fprintf(config.trace, "%8.2f  handoff to leg %zu at key scene %u after %s: %s, %s, %d markers, waited %.1f s\n", e.t_s,
                 e.leg, e.key_scene, e.after == pipeline::Leg::Gap ? "gap" : e.after == pipeline::Leg::Join ? "join" : "servo",
                 e.ok ? "ok" : "FAILED", e.outcome, e.acquired, e.waited_s);
  }
  if (t - traced_s < config.trace_period_s && !finished) return;
  traced_s = t;
  const auto& s = rep.status();
  const auto& camera = truth.camera.position;
  constexpr double deg = 180.0 / std::numbers::pi;
  // The base's true steering and turret (world frame) beside the command
  // (m/s, deg/s): which way the wheels point shows what the law asked.
  std::fprintf(config.trace,
               "%8.2f  (%6.2f, %6.2f)  steer %6.1f turret %6.1f  cmd %s%+.3f %+5.1f %+5.1f  %-9s leg %zu/%zu  at %u -> %u "
               "(goal %u)  tracked %d  err %.2f px  cond %.1f  %s\n",
               t, camera[0], camera[1], truth.robot.steer_rad * deg, truth.robot.turret_rad * deg, cmd.hold ? "hold " : "",
               cmd.trans_mps, cmd.steer_radps * deg, cmd.turret_radps * deg, pipeline::repeat_state_name(s.state), s.leg,
               rep.schedule().legs.size(), s.key_scene, s.target, s.goal, s.tracked, s.pixel_error, s.condition, s.reason);
}

}  // namespace

pipeline::CameraModel half_camera(pipeline::CameraModel cam) {
  cam.width /= 2;
  cam.height /= 2;
  cam.K = cv::Matx33d(cam.K(0, 0) / 2, 0, (cam.K(0, 2) + 0.5) / 2 - 0.5, 0, cam.K(1, 1) / 2, (cam.K(1, 2) + 0.5) / 2 - 0.5,
                      0, 0, 1);
  return cam;
}

void perturbation(uint64_t seed, double& side_m, double& heading_rad) {
  std::mt19937_64 rng(seed * 7919 + 17);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  side_m = 0.2 * u(rng);
  heading_rad = 5.0 * std::numbers::pi / 180.0 * u(rng);
}

namespace {
double thread_cpu_ms() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) * 1e3 + static_cast<double>(ts.tv_nsec) * 1e-6;
}
// A step's start: wall and thread CPU time.
struct StepStart {
  std::chrono::steady_clock::time_point wall = std::chrono::steady_clock::now();
  double cpu_ms = thread_cpu_ms();
};
void note_step(const LoopConfig& config, const StepStart& began) {
  if (config.step_ms)
    config.step_ms->push_back(
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - began.wall).count());
  if (config.step_cpu_ms) config.step_cpu_ms->push_back(thread_cpu_ms() - began.cpu_ms);
}
}  // namespace

Taught teach_route(const sim::World& world, const sim::Route& route, const LoopConfig& config,
                   pipeline::MapEditSink* sink) {
  Taught out;
  sim::SimLoop loop(world, config.camera, loop_config(config, route.start_x, route.start_y, route.start_heading_rad, 1));
  sim::Guide guide(route, loop.config().driver);
  mapstore::Map map;
  pipeline::Teacher teacher(map, sink, config.camera, config.teacher);
  std::map<uint64_t, FloorPose> truth_at;  // frame seq -> true camera pose
  const double limit_s = 60.0 + 4.0 * route.length_m() / std::max(0.05, route.speed_mps);
  bool done = false, have_odom = false;
  double last_x = 0.0, last_y = 0.0;
  while (!done && loop.t() < limit_s) {
    loop.step();
    if (loop.frame_ready()) {
      pipeline::TeachFrame f;
      f.seq = loop.frame_seq();
      f.stamp_s = static_cast<double>(loop.frame_stamp_ns()) * 1e-9;
      const auto& o = loop.odometry();
      f.pose = {o.x_m, o.y_m, o.steer_rad, o.turret_rad};
      if (have_odom) out.odometry_m += std::hypot(o.x_m - last_x, o.y_m - last_y);
      last_x = o.x_m, last_y = o.y_m, have_odom = true;
      const StepStart began;
      const pipeline::TeachStep& step = teacher.step(loop.grey(), config.teach_grey ? cv::Mat() : loop.bgr(), f);
      note_step(config, began);
      if (config.teach_stages) config.teach_stages->push_back(step.times);
      truth_at[f.seq] = floor_pose(loop.frame_truth());
      const auto& p = loop.frame_truth().camera.position;
      out.path.emplace_back(p[0], p[1]);
    }
    if (!loop.servo_tick()) continue;
    const auto tr = loop.truth().robot;
    const sim::GuideCommand g = guide.update(tr.x_m, tr.y_m, tr.steer_rad, tr.turret_rad, loop.t());
    if (!g.mark.empty()) teacher.mark(std::string(g.mark));
    if (g.done) {
      teacher.stop();
      done = true;
      loop.stop();
      break;
    }
    loop.command(g.trans_mps, g.steer_radps, g.turret_radps);
  }
  out.seconds = loop.t();
  if (!done) out.error = "the guide did not finish the route in " + std::to_string(limit_s) + " s";
  out.map = teacher.map();
  out.route_m = route.length_m();
  out.start_x_m = route.start_x, out.start_y_m = route.start_y, out.start_heading_rad = route.start_heading_rad;
  if (!out.map.key_scenes.empty()) out.start_key_scene = out.map.key_scenes.front().id;
  for (const auto& p : out.map.places) {
    const auto* k = out.map.key_scene(p.key_scene);
    if (k == nullptr) continue;
    auto it = truth_at.find(k->frame.seq);
    if (it != truth_at.end()) out.places[p.name] = it->second;
  }
  return out;
}

Taught taught_elsewhere(const std::string& map_path, const std::string& marks_path, const sim::Route& route,
                        const LoopConfig& config) {
  Taught out;
  out.route_m = route.length_m();
  mapstore::ReadReport report;
  if (const auto s = mapstore::read_map(map_path, out.map, report); !s.ok()) {
    out.error = s.message;
    return out;
  }
  if (!out.map.key_scenes.empty()) out.start_key_scene = out.map.key_scenes.front().id;
  std::ifstream in(marks_path);
  if (!in) {
    out.error = marks_path + ": " + std::strerror(errno);
    return out;
  }
  std::string line, last;
  double last_steer = 0.0;
  for (int n = 1; std::getline(in, line); ++n) {
    if (line.empty()) continue;
    const auto j = nlohmann::json::parse(line, nullptr, false);
    if (j.is_discarded() || !j.is_object() || !j.contains("place") || !j["place"].is_string() ||
        !j.value("x", nlohmann::json()).is_number() || !j.value("y", nlohmann::json()).is_number() ||
        !j.value("steer", nlohmann::json()).is_number() || !j.value("turret", nlohmann::json()).is_number()) {
      out.error = marks_path + ":" + std::to_string(n) + ": not a mark (a JSON object with place, x, y, steer, turret)";
      return out;
    }
    const std::string place = j["place"];
    const double x = j["x"], y = j["y"], turret = j["turret"];
    const auto camera = sim::camera_pose(config.camera, x, y, turret).position;
    out.places[place] = {camera[0], camera[1], turret};
    out.start_x_m = x, out.start_y_m = y, last_steer = j["steer"];
    last = place;
  }
  if (last.empty()) {
    out.error = marks_path + ": no mark in it";
    return out;
  }
  for (const auto& p : out.map.places)
    if (!out.places.contains(p.name)) {
      out.error = map_path + ": place '" + p.name + "' has no mark in " + marks_path;
      return out;
    }
  const auto at = std::find_if(out.map.places.begin(), out.map.places.end(), [&](const auto& p) { return p.name == last; });
  if (at == out.map.places.end()) {
    out.error = marks_path + ": the last mark, '" + last + "', is no place of " + map_path;
    return out;
  }
  out.start_key_scene = at->key_scene;
  // The Nomad's wheels and turret: the simulated robot starts with both on
  // one heading, the wheels' (the turret's is the mark's heading in places).
  out.start_heading_rad = last_steer;
  return out;
}

namespace {

void score(GoalRun& run, const FloorPose& end, const FloorPose& goal) {
  run.err_cm = 100.0 * std::hypot(end.x_m - goal.x_m, end.y_m - goal.y_m);
  run.err_deg = std::abs(std::remainder(end.heading_rad - goal.heading_rad, 2 * std::numbers::pi)) * 180.0 / std::numbers::pi;
}

// One repeat on `loop` as it stands, from key scene `current` to run.place,
// until it arrives, fails or the loop's clock passes `limit_s`; scored
// against `goal`. Returns the key scene the next repeat starts from.
uint32_t drive_to(sim::SimLoop& loop, const Taught& taught, uint32_t current, const FloorPose& goal,
                  const LoopConfig& config, double limit_s, GoalRun& run) {
  pipeline::Repeater rep(taught.map, config.camera, config.repeat);
  const std::string refused = rep.start(current, run.place);
  if (!refused.empty()) {
    // Scored where the robot stands: a refused repeat is a goal missed by
    // that much, not one at 0 cm.
    run.reason = refused;
    score(run, floor_pose(loop.truth()), goal);
    return current;
  }
  const double t0 = loop.t();
  // navd's predictor thread, run here in step: each frame's predictions come
  // from the previous frame's input (navd's are at least that late), so the
  // run reproduces exactly.
  pipeline::PredictorConfig pc;
  pc.focal_px = config.camera.focal_px();
  pc.window_sigmas = config.repeat.predict_sigmas;
  pc.max_window_px = config.repeat.predict_max_window_px;
  pipeline::KeyScenePredictor predictor(pc);
  pipeline::KnownScene known;
  pipeline::LastFix fix;
  bool after_gap = false;
  std::size_t events_seen = 0;
  pipeline::PredictorInput predictor_in;
  pipeline::MarkerPredictions predictions;
  // The predictions of the last prediction_age_frames frames, oldest first:
  // the front is what the Repeater gets.
  const std::size_t age = static_cast<std::size_t>(std::max(1, config.prediction_age_frames));
  std::deque<pipeline::MarkerPredictions> made;
  const pipeline::MarkerPredictions none;
  // Commands on their way to the robot: when each arrives, and what it is.
  std::deque<std::pair<double, pipeline::VelocityCommand>> in_flight;
  pipeline::VelocityCommand applied;
  pipeline::VelocityCommand cmd;
  bool finished = false;
  std::size_t traced_events = 0, traced_refusals = 0;
  double traced_s = -1e9;
  while (!finished && loop.t() < limit_s) {
    loop.step();
    if (loop.frame_ready()) {
      const StepStart began;
      const pipeline::MarkerPredictions& delivered = made.size() == age ? made.front() : none;
      const auto out =
          rep.step(loop.grey(), loop.frame_seq(), pipeline::odometry_sample(loop.odometry()), loop.t(), &delivered);
      note_step(config, began);
      const bool in_gap = std::strcmp(out.status->reason, "replaying the taught odometry across a gap") == 0;
      if (after_gap && !in_gap) {
        run.predicted_after_gap += out.status->predicted_finds - run.predicted_finds;
        run.unpredicted_after_gap += out.status->unpredicted_finds - run.unpredicted_finds;
      }
      if (in_gap) after_gap = true;
      else if (rep.events().size() > events_seen) after_gap = false;
      events_seen = rep.events().size();
      run.predicted_finds = out.status->predicted_finds;
      run.unpredicted_finds = out.status->unpredicted_finds;
      rep.predictor_input(predictor_in);
      // The markers found now where the carried prediction the Repeater got
      // put them (their ids, whichever key scene the input names now).
      if (delivered.by_odometry && delivered.failure == 0)
        for (int i = 0; i < delivered.count; ++i)
          for (int j = 0; j < predictor_in.count; ++j) {
            if (predictor_in.id[j] != delivered.id[i] || !predictor_in.seen[j]) continue;
            const auto px = config.camera.pixel_from_level({predictor_in.u[j], predictor_in.v[j]});
            if (!px) break;
            run.odometry_find_err_px.push_back(std::hypot(px->x - delivered.x[i], px->y - delivered.y[i]));
            run.odometry_find_sigma_px.push_back(delivered.sigma_px[i]);
            break;
          }
      if (config.odometry_prior) pipeline::predict_markers(predictor_in, config.camera, predictor, known, fix, predictions);
      else pipeline::predict_markers(predictor_in, config.camera, predictor, known, predictions);
      if (made.size() == age) made.pop_front();
      made.push_back(predictions);
      run.odometry_predictions += predictions.by_odometry && predictions.failure == 0 ? 1 : 0;
      run.odometry_refused +=
          predictions.failure == static_cast<uint8_t>(pipeline::PredictFailure::WindowTooLarge) ? 1 : 0;
      cmd = out.command;
      const auto& p = loop.frame_truth().camera.position;
      run.path.emplace_back(p[0], p[1]);
      finished = out.status->state == pipeline::RepeatState::Arrived || out.status->state == pipeline::RepeatState::Failed;
      if (config.trace)
        trace(config, rep, loop.t(), loop.frame_truth(), cmd, traced_events, traced_refusals, traced_s, finished);
    }
    if (loop.servo_tick()) {
      pipeline::VelocityCommand sent = cmd;
      if (finished) sent.hold = true;
      in_flight.emplace_back(loop.t() + config.command_latency_s, sent);
      while (!in_flight.empty() && in_flight.front().first <= loop.t() + 1e-9) {
        applied = in_flight.front().second;
        in_flight.pop_front();
      }
      if (applied.hold) loop.command(0.0, 0.0, 0.0);
      else loop.command(applied.trans_mps, applied.steer_radps, applied.turret_radps);
    }
  }
  run.seconds = loop.t() - t0;
  // Let the robot come to rest before scoring.
  for (int i = 0; i < 20; ++i) {
    loop.step_to_servo_tick();
    loop.command(0.0, 0.0, 0.0);
  }
  const auto& st = rep.status();
  run.reached = st.state == pipeline::RepeatState::Arrived;
  run.heading_only = run.reached && st.heading_only;
  run.reason = st.reason;
  if (!finished) run.reason = "out of time: " + run.reason;
  run.handoffs = st.handoffs;
  run.handoff_failures = st.handoff_failures;
  run.turret_corrections = st.turret_corrections;
  run.predicted_finds = st.predicted_finds;
  run.unpredicted_finds = st.unpredicted_finds;
  run.rejected = st.rejected;
  run.stuck = st.stuck;
  run.anchors = st.anchors;
  run.gaps_anchored = st.gaps_anchored;
  run.leg_replays = st.leg_replays;
  run.sets_refused = st.sets_refused;
  run.frame_views = st.frame_views;
  run.frame_views_refused = st.frame_views_refused;
  run.max_off_trail_m = st.max_off_trail_m;
  run.blocked_s = st.blocked_s;
  run.events = rep.events();
  score(run, floor_pose(loop.truth()), goal);
  // Where the next repeat starts, as navd's RouteNavigator keeps it: the
  // goal once arrived, else the last key scene reached.
  return run.reached ? st.goal : st.key_scene != 0 ? st.key_scene : current;
}

}  // namespace

GoalRun repeat_to(const sim::World& world, const sim::Route& route, const Taught& taught, const std::string& place,
                  const LoopConfig& config, double side_m, double heading_rad, const Faults& faults, uint64_t seed) {
  GoalRun run;
  run.place = place;
  const double h = route.start_heading_rad;
  auto sc = loop_config(config, route.start_x - side_m * std::sin(h), route.start_y + side_m * std::cos(h),
                        h + heading_rad, seed);
  sc.effects.exposure_drift = faults.exposure_drift;
  const auto goal_it = taught.places.find(place);
  if (goal_it == taught.places.end()) {
    run.reason = "the place has no taught truth";
    return run;
  }
  const FloorPose goal = goal_it->second;
  if (faults.occluder) {
    // Across the taught path, halfway to the place, 1.2 m either side of it,
    // timed to pass while the robot approaches.
    const double gx = goal.x_m - route.start_x, gy = goal.y_m - route.start_y;
    const double len = std::hypot(gx, gy);
    if (len > 0.5) {
      const cv::Point2d dir(gx / len, gy / len), perp(-dir.y, dir.x);
      const cv::Point2d mid(route.start_x + 0.5 * gx, route.start_y + 0.5 * gy);
      sim::Occluder o;
      o.from = mid + 1.2 * perp;
      o.to = mid - 1.2 * perp;
      o.start_s = std::max(2.0, (0.5 * len - 1.5) / std::max(0.1, route.speed_mps * 0.6));
      sc.occluders.push_back(o);
    }
  }
  sim::SimLoop loop(world, config.camera, sc);
  drive_to(loop, taught, taught.start_key_scene, goal, config, 90.0 + 6.0 * taught.route_m / std::max(0.05, route.speed_mps), run);
  return run;
}

std::vector<GoalRun> repeat_chain(const sim::World& world, const sim::Route& route, const Taught& taught,
                                  const LoopConfig& config, uint64_t seed) {
  std::vector<GoalRun> runs;
  sim::SimLoop loop(world, config.camera, loop_config(config, taught.start_x_m, taught.start_y_m, taught.start_heading_rad, seed));
  uint32_t current = taught.start_key_scene;
  for (const auto& p : taught.map.places) {
    GoalRun& run = runs.emplace_back();
    run.place = p.name;
    const auto goal = taught.places.find(p.name);
    if (goal == taught.places.end()) {
      run.reason = "the place has no taught truth";
      continue;
    }
    const double limit_s = loop.t() + 90.0 + 6.0 * taught.route_m / std::max(0.05, route.speed_mps);
    current = drive_to(loop, taught, current, goal->second, config, limit_s, run);
  }
  return runs;
}

}  // namespace navbench
