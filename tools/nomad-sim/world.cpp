// World loading: see world.hpp. Surfaces are baked into tiles once at load,
// so rendering is one texture lookup per pixel.
#include "world.hpp"

#include "pipeline/yaml_file.hpp"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <numbers>

namespace sim {
namespace {

struct LoadError {
  std::string message;
};

[[noreturn]] void fail(const std::string& where, const std::string& what) { throw LoadError{where + ": " + what}; }

double number(const cv::FileNode& n, const std::string& key, const std::string& where, double fallback, bool required,
              double lo = -1e9, double hi = 1e9) {
  const cv::FileNode v = n[key];
  if (v.empty()) {
    if (required) fail(where, "missing key '" + key + "'");
    return fallback;
  }
  if (!v.isReal() && !v.isInt()) fail(where + "." + key, "must be a number");
  const double d = static_cast<double>(v);
  if (!std::isfinite(d) || d < lo || d > hi)
    fail(where + "." + key, "must be in [" + std::to_string(lo) + ", " + std::to_string(hi) + "]");
  return d;
}

std::string text(const cv::FileNode& n, const std::string& key, const std::string& where, const std::string& fallback,
                 bool required) {
  const cv::FileNode v = n[key];
  if (v.empty()) {
    if (required) fail(where, "missing key '" + key + "'");
    return fallback;
  }
  if (!v.isString()) fail(where + "." + key, "must be a string");
  return static_cast<std::string>(v);
}

cv::Vec3b colour(const cv::FileNode& n, const std::string& key, const std::string& where, cv::Vec3b fallback) {
  const cv::FileNode v = n[key];
  if (v.empty()) return fallback;
  if (!v.isSeq() || v.size() != 3) fail(where + "." + key, "must be a list of three 0..255 values [b, g, r]");
  cv::Vec3b c;
  for (int i = 0; i < 3; ++i) {
    if (!v[i].isInt() || static_cast<int>(v[i]) < 0 || static_cast<int>(v[i]) > 255)
      fail(where + "." + key, "must be a list of three 0..255 values [b, g, r]");
    c[i] = static_cast<uchar>(static_cast<int>(v[i]));
  }
  return c;
}

cv::Point2d point(const cv::FileNode& n, const std::string& key, const std::string& where) {
  const cv::FileNode v = n[key];
  if (v.empty()) fail(where, "missing key '" + key + "'");
  if (!v.isSeq() || v.size() != 2 || !(v[0].isReal() || v[0].isInt()) || !(v[1].isReal() || v[1].isInt()))
    fail(where + "." + key, "must be [x, y] in metres");
  return {static_cast<double>(v[0]), static_cast<double>(v[1])};
}

std::string resolve(const std::string& path, const std::string& world_file) {
  if (path.empty() || path[0] == '/') return path;
  return (std::filesystem::path(world_file).parent_path() / path).string();
}

cv::Mat read_image(const std::string& path, const std::string& where) {
  cv::Mat img = cv::imread(path, cv::IMREAD_COLOR);
  if (img.empty()) fail(where, "cannot read image '" + path + "'");
  return img;
}

// Deterministic value noise: smooth texture with structure at `cells` scale
// plus fine grain, so SSD patches have something to lock on to.
cv::Mat noise_tile(int size, int cells, cv::Vec3b base, double contrast, uint32_t seed) {
  cv::RNG rng(seed);
  cv::Mat coarse(cells, cells, CV_32F), fine(size, size, CV_32F);
  rng.fill(coarse, cv::RNG::UNIFORM, -1.0, 1.0);
  rng.fill(fine, cv::RNG::NORMAL, 0.0, 0.25);
  cv::Mat big;
  // Wrap-around upsampling keeps the tile seamless.
  cv::Mat padded;
  cv::copyMakeBorder(coarse, padded, 1, 1, 1, 1, cv::BORDER_WRAP);
  cv::resize(padded, big, cv::Size(), static_cast<double>(size) / cells, static_cast<double>(size) / cells,
             cv::INTER_CUBIC);
  const int off = size / cells;
  cv::Mat tile = big(cv::Rect(off, off, size, size)).clone() + fine;
  cv::Mat out(size, size, CV_8UC3);
  for (int y = 0; y < size; ++y)
    for (int x = 0; x < size; ++x) {
      const double f = 1.0 + contrast * tile.at<float>(y, x);
      for (int c = 0; c < 3; ++c) out.at<cv::Vec3b>(y, x)[c] = cv::saturate_cast<uchar>(base[c] * f);
    }
  return out;
}

Surface make_surface(const cv::FileNode& n, const std::string& where, const std::string& world_file,
                     cv::Vec3b default_colour, uint32_t seed) {
  Surface s;
  if (n.empty()) {
    s.bgr = cv::Mat(1, 1, CV_8UC3, cv::Scalar(default_colour[0], default_colour[1], default_colour[2]));
  } else {
    if (!n.isMap()) fail(where, "must be a map (colour, image or pattern)");
    const cv::Vec3b c = colour(n, "colour", where, default_colour);
    const std::string image = text(n, "image", where, "", false);
    const std::string pattern = text(n, "pattern", where, "", false);
    const double scale = number(n, "scale_m", where, 1.0, false, 0.001, 100.0);
    if (!image.empty()) {
      s.bgr = read_image(resolve(image, world_file), where + ".image");
      s.tile_w_m = scale;
      s.tile_h_m = scale * s.bgr.rows / s.bgr.cols;
    } else if (pattern == "noise") {
      s.bgr = noise_tile(256, 8, c, number(n, "contrast", where, 0.25, false, 0.0, 2.0), seed);
      s.tile_w_m = s.tile_h_m = scale;
    } else if (pattern == "checker" || pattern == "stripes") {
      const cv::Vec3b c2 = colour(n, "colour2", where, cv::Vec3b(c[0] / 2, c[1] / 2, c[2] / 2));
      s.bgr = cv::Mat(64, 64, CV_8UC3);
      for (int y = 0; y < 64; ++y)
        for (int x = 0; x < 64; ++x) {
          const bool first = pattern == "checker" ? ((x < 32) == (y < 32)) : x < 32;
          s.bgr.at<cv::Vec3b>(y, x) = first ? c : c2;
        }
      s.tile_w_m = s.tile_h_m = scale;
    } else if (pattern.empty()) {
      s.bgr = cv::Mat(1, 1, CV_8UC3, cv::Scalar(c[0], c[1], c[2]));
    } else {
      fail(where + ".pattern", "must be noise, checker or stripes, not '" + pattern + "'");
    }
  }
  // Power-of-two tiles let the renderer wrap texture coordinates with a mask.
  auto pow2 = [](int v) {
    int p = 1;
    while (p < v && p < 1024) p *= 2;
    return p;
  };
  const cv::Size tile(pow2(s.bgr.cols), pow2(s.bgr.rows));
  if (tile != s.bgr.size()) cv::resize(s.bgr, s.bgr, tile, 0, 0, cv::INTER_AREA);
  cv::cvtColor(s.bgr, s.gray, cv::COLOR_BGR2GRAY);
  return s;
}

Overlay make_overlay(const cv::FileNode& n, const std::string& where, const std::string& world_file,
                     const std::map<std::string, int>& walls, const std::vector<Wall>& wall_list, OverlayKind kind) {
  Overlay o;
  o.kind = kind;
  const std::string wall = text(n, "wall", where, "", true);
  const auto it = walls.find(wall);
  if (it == walls.end()) fail(where + ".wall", "no wall named '" + wall + "'");
  o.wall = it->second;
  o.name = text(n, "name", where, wall + "@" + std::to_string(number(n, "u", where, 0, true)), false);
  const std::string side = text(n, "side", where, "left", false);
  if (side != "left" && side != "right") fail(where + ".side", "must be left or right");
  o.side = side == "left" ? 1 : -1;
  const Wall& w = wall_list[static_cast<std::size_t>(o.wall)];
  o.u0 = number(n, "u", where, 0, true, 0.0, w.length);
  o.z0 = number(n, "z", where, 0, true, 0.0, w.height);
  o.width = number(n, "width", where, 0, true, 0.01, w.length - o.u0);
  o.height = number(n, "height", where, 0, true, 0.01, w.height - o.z0);
  o.border_m = number(n, "border_m", where, 0.0, false, 0.0, std::min(o.width, o.height) / 2.1);
  const cv::Vec3b border = colour(n, "border_colour", where, cv::Vec3b(20, 20, 20));
  const std::string image = text(n, "image", where, "", false);
  // Content resolution: 500 texels per metre, or the photograph's own.
  const int tex_w = std::max(8, static_cast<int>(std::lround(o.width * 500)));
  const int tex_h = std::max(8, static_cast<int>(std::lround(o.height * 500)));
  if (!image.empty()) {
    cv::resize(read_image(resolve(image, world_file), where + ".image"), o.bgr, cv::Size(tex_w, tex_h), 0, 0,
               cv::INTER_AREA);
  } else {
    const cv::Vec3b c = colour(n, "colour", where, cv::Vec3b(40, 40, 40));
    o.bgr = cv::Mat(tex_h, tex_w, CV_8UC3, cv::Scalar(c[0], c[1], c[2]));
  }
  if (o.border_m > 0) {
    const int bw = std::max(1, static_cast<int>(std::lround(o.border_m / o.width * tex_w)));
    const int bh = std::max(1, static_cast<int>(std::lround(o.border_m / o.height * tex_h)));
    const cv::Scalar bc(border[0], border[1], border[2]);
    o.bgr.rowRange(0, bh).setTo(bc);
    o.bgr.rowRange(tex_h - bh, tex_h).setTo(bc);
    o.bgr.colRange(0, bw).setTo(bc);
    o.bgr.colRange(tex_w - bw, tex_w).setTo(bc);
  }
  cv::cvtColor(o.bgr, o.gray, cv::COLOR_BGR2GRAY);
  return o;
}

// Distance between segments ab and cd (zero when they cross).
double segment_distance(cv::Point2d a, cv::Point2d b, cv::Point2d c, cv::Point2d d) {
  auto cross = [](cv::Point2d u, cv::Point2d v) { return u.x * v.y - u.y * v.x; };
  const double d1 = cross(b - a, c - a), d2 = cross(b - a, d - a), d3 = cross(d - c, a - c), d4 = cross(d - c, b - c);
  if (((d1 > 0) != (d2 > 0)) && ((d3 > 0) != (d4 > 0))) return 0.0;
  auto to_segment = [](cv::Point2d p, cv::Point2d s0, cv::Point2d s1) {
    const cv::Point2d e = s1 - s0;
    const double len2 = e.dot(e);
    const double f = len2 > 0 ? std::clamp((p - s0).dot(e) / len2, 0.0, 1.0) : 0.0;
    return cv::norm(p - (s0 + f * e));
  };
  return std::min({to_segment(a, c, d), to_segment(b, c, d), to_segment(c, a, b), to_segment(d, a, b)});
}

// The robot body's radius plus a margin a guide can hold to.
constexpr double kRouteClearance = 0.235 + 0.25;

Route make_route(const cv::FileNode& n, const std::string& where, const World& world) {
  if (!n.isMap()) fail(where, "must be a map (name, start, speed_mps, waypoints, marks)");
  Route r;
  r.name = text(n, "name", where, "", true);
  r.start_x = world.start_x;
  r.start_y = world.start_y;
  r.start_heading_rad = world.start_heading_rad;
  const cv::FileNode start = n["start"];
  if (!start.empty()) {
    r.start_x = number(start, "x", where + ".start", 0.0, true);
    r.start_y = number(start, "y", where + ".start", 0.0, true);
    r.start_heading_rad = number(start, "heading_deg", where + ".start", 0.0, false, -360, 360) * std::numbers::pi / 180;
  }
  r.speed_mps = number(n, "speed_mps", where, 0.3, false, 0.05, 0.508);
  const cv::FileNode wps = n["waypoints"];
  if (wps.empty() || !wps.isSeq() || wps.size() == 0) fail(where + ".waypoints", "must be a non-empty list");
  for (std::size_t i = 0; i < wps.size(); ++i) {
    const cv::FileNode w = wps[static_cast<int>(i)];
    const std::string at = where + ".waypoints[" + std::to_string(i) + "]";
    RouteWaypoint wp;
    if (w.isSeq()) {
      if (w.size() != 2 || !(w[0].isReal() || w[0].isInt()) || !(w[1].isReal() || w[1].isInt()))
        fail(at, "must be [x, y] in metres or { at: [x, y], turret_deg: D }");
      wp.at = {static_cast<double>(w[0]), static_cast<double>(w[1])};
    } else if (w.isMap()) {
      wp.at = point(w, "at", at);
      if (!w["turret_deg"].empty()) wp.turret_rad = number(w, "turret_deg", at, 0.0, true, -360, 360) * std::numbers::pi / 180;
    } else {
      fail(at, "must be [x, y] in metres or { at: [x, y], turret_deg: D }");
    }
    const cv::Point2d from = r.waypoints.empty() ? cv::Point2d(r.start_x, r.start_y) : r.waypoints.back().at;
    if (cv::norm(wp.at - from) < 0.05) fail(at, "is on the previous waypoint (or the start)");
    for (const Wall& wall : world.walls)
      if (segment_distance(from, wp.at, wall.a, wall.b) < kRouteClearance)
        fail(at, "the way here passes within " + std::to_string(kRouteClearance) + " m of wall '" + wall.name + "'");
    r.waypoints.push_back(wp);
  }
  const cv::FileNode marks = n["marks"];
  if (!marks.empty()) {
    if (!marks.isSeq()) fail(where + ".marks", "must be a list of { name: PLACE, waypoint: K }");
    for (std::size_t i = 0; i < marks.size(); ++i) {
      const cv::FileNode m = marks[static_cast<int>(i)];
      const std::string at = where + ".marks[" + std::to_string(i) + "]";
      const std::string name = text(m, "name", at, "", true);
      if (name.empty()) fail(at + ".name", "must not be empty");
      const double k = number(m, "waypoint", at, 0, true, 0, static_cast<double>(r.waypoints.size() - 1));
      if (k != std::floor(k)) fail(at + ".waypoint", "must be a waypoint index");
      for (const RouteWaypoint& wp : r.waypoints)
        if (wp.mark == name) fail(at + ".name", "place '" + name + "' is marked twice");
      std::string& slot = r.waypoints[static_cast<std::size_t>(k)].mark;
      if (!slot.empty()) fail(at + ".waypoint", "waypoint already marks '" + slot + "'");
      slot = name;
    }
  }
  return r;
}

}  // namespace

double Route::length_m() const {
  double len = 0.0;
  cv::Point2d from(start_x, start_y);
  for (const RouteWaypoint& w : waypoints) {
    len += cv::norm(w.at - from);
    from = w.at;
  }
  return len;
}

const Route* World::route(const std::string& route_name) const {
  for (const Route& r : routes)
    if (r.name == route_name) return &r;
  return nullptr;
}

std::array<cv::Point3d, 4> World::corners(const Overlay& o) const {
  const Wall& w = walls[static_cast<std::size_t>(o.wall)];
  auto at = [&](double u, double z) { return cv::Point3d(w.a.x + w.dir.x * u, w.a.y + w.dir.y * u, z); };
  const double ul = o.side > 0 ? o.u0 + o.width : o.u0;  // the viewer's left edge
  const double ur = o.side > 0 ? o.u0 : o.u0 + o.width;
  return {at(ul, o.z0 + o.height), at(ur, o.z0 + o.height), at(ur, o.z0), at(ul, o.z0)};
}

std::array<cv::Point3d, 4> World::inner_corners(const Overlay& o) const {
  Overlay in = o;
  in.u0 += o.border_m;
  in.z0 += o.border_m;
  in.width -= 2 * o.border_m;
  in.height -= 2 * o.border_m;
  return corners(in);
}

rt::Result<World> load_world(const std::string& path) {
  World world;
  world.file = path;
  auto fs = pipeline::open_yaml(path, "world file");
  if (!fs) return fs.error();
  try {
    const cv::FileNode root = (*fs)->root();
    world.name = text(root, "name", path, std::filesystem::path(path).stem().string(), false);
    world.ceiling_height = number(root, "ceiling_height", path, 2.6, false, 1.0, 20.0);
    const cv::FileNode start = root["start"];
    if (!start.empty()) {
      world.start_x = number(start, "x", path + ": start", 0.0, true);
      world.start_y = number(start, "y", path + ": start", 0.0, true);
      world.start_heading_rad = number(start, "heading_deg", path + ": start", 0.0, false) * std::numbers::pi / 180;
    }
    world.floor = make_surface(root["floor"], path + ": floor", path, cv::Vec3b(100, 100, 100), 7);
    world.ceiling = make_surface(root["ceiling"], path + ": ceiling", path, cv::Vec3b(210, 210, 210), 8);
    const cv::FileNode walls = root["walls"];
    if (walls.empty() || !walls.isSeq() || walls.size() == 0) return rt::make_error(path + ": 'walls' must be a non-empty list");
    std::map<std::string, int> by_name;
    for (std::size_t i = 0; i < walls.size(); ++i) {
      const cv::FileNode n = walls[static_cast<int>(i)];
      const std::string where = path + ": walls[" + std::to_string(i) + "]";
      Wall w;
      w.name = text(n, "name", where, "wall" + std::to_string(i), false);
      w.a = point(n, "from", where);
      w.b = point(n, "to", where);
      w.length = std::hypot(w.b.x - w.a.x, w.b.y - w.a.y);
      if (w.length < 1e-3) fail(where, "wall has zero length");
      w.dir = (w.b - w.a) / w.length;
      w.height = number(n, "height", where, world.ceiling_height, false, 0.1, 20.0);
      w.brightness = number(n, "brightness", where, 1.0, false, 0.0, 4.0);
      w.surface = make_surface(n["surface"], where + ".surface", path, cv::Vec3b(170, 170, 170), 100 + static_cast<uint32_t>(i));
      if (by_name.count(w.name)) fail(where + ".name", "duplicate wall name '" + w.name + "'");
      by_name[w.name] = static_cast<int>(i);
      world.walls.push_back(std::move(w));
    }
    for (const auto& [key, kind] : {std::pair{"rectangles", OverlayKind::Rectangle}, std::pair{"patches", OverlayKind::ColourPatch}}) {
      const cv::FileNode list = root[key];
      if (list.empty()) continue;
      if (!list.isSeq()) fail(path + ": " + key, "must be a list");
      for (std::size_t i = 0; i < list.size(); ++i)
        world.overlays.push_back(make_overlay(list[static_cast<int>(i)],
                                              path + ": " + key + "[" + std::to_string(i) + "]", path, by_name,
                                              world.walls, kind));
    }
    const cv::FileNode routes = root["routes"];
    if (!routes.empty()) {
      if (!routes.isSeq()) fail(path + ": routes", "must be a list");
      for (std::size_t i = 0; i < routes.size(); ++i) {
        const std::string where = path + ": routes[" + std::to_string(i) + "]";
        Route r = make_route(routes[static_cast<int>(i)], where, world);
        if (world.route(r.name)) fail(where + ".name", "duplicate route name '" + r.name + "'");
        world.routes.push_back(std::move(r));
      }
    }
  } catch (const LoadError& e) {
    return rt::make_error(e.message);
  } catch (const cv::Exception& e) {
    return rt::make_error(path + ": " + e.msg);
  }
  return world;
}

}  // namespace sim
