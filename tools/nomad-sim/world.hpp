// nomad-sim's world: a building as a file. Walls are vertical segments with a
// height and a surface (flat colour, tiled photograph, or procedural pattern);
// rectangles (door windows, posters, frames) and colour patches sit on one
// side of a wall; floor and ceiling have surfaces of their own; the robot's
// start pose and the routes a guide drives are part of the world. Read from
// YAML through cv::FileStorage, with errors that name the file and the entry.
#pragma once

#include <opencv2/core.hpp>

#include <array>
#include <optional>
#include <string>
#include <vector>

#include "rt/result.hpp"

namespace sim {

// Every surface becomes a tile: a texture (BGR and grey) repeated every
// tile_m metres along the wall (or in x and y on the floor).
struct Surface {
  cv::Mat bgr;
  cv::Mat gray;
  double tile_w_m = 1.0;
  double tile_h_m = 1.0;
};

struct Wall {
  std::string name;
  cv::Point2d a, b;
  double height = 2.5;
  double brightness = 1.0;
  Surface surface;
  double length = 0.0;
  cv::Point2d dir;  // unit, a -> b
};

enum class OverlayKind { Rectangle, ColourPatch };

// A rectangle on one side of a wall: u along the wall from `a`, z above the
// floor. side +1: left of a->b, -1: right.
struct Overlay {
  OverlayKind kind = OverlayKind::Rectangle;
  std::string name;
  int wall = 0;
  int side = 1;
  double u0 = 0.0, z0 = 0.0, width = 0.0, height = 0.0;
  double border_m = 0.0;
  cv::Mat bgr;  // content (with border painted in), as seen from the front
  cv::Mat gray;
};

// A route through the world for the simulated human guide (guide.hpp): a
// start pose, then waypoints joined by straight segments. A waypoint may
// give the turret's heading (world frame) held on the way to it (default:
// along the travel); a marked waypoint is a place: the guide stops there and
// presses MARK with its name.
struct RouteWaypoint {
  cv::Point2d at;
  std::optional<double> turret_rad;
  std::string mark;  // empty: not a place
};

struct Route {
  std::string name;
  double start_x = 0.0, start_y = 0.0, start_heading_rad = 0.0;
  double speed_mps = 0.3;
  std::vector<RouteWaypoint> waypoints;
  double length_m() const;  // start to the last waypoint along the segments
};

struct World {
  std::string name;
  std::string file;
  std::vector<Wall> walls;
  std::vector<Overlay> overlays;
  Surface floor;
  Surface ceiling;
  double ceiling_height = 2.6;
  double start_x = 0.0, start_y = 0.0, start_heading_rad = 0.0;
  std::vector<Route> routes;

  const Route* route(const std::string& name) const;  // nullptr when there is none
  // An overlay's corners in world coordinates, in order around it as seen
  // from the front: top-left, top-right, bottom-right, bottom-left.
  std::array<cv::Point3d, 4> corners(const Overlay& o) const;
  // The overlay's outer corners (border included) vs. its inner content.
  std::array<cv::Point3d, 4> inner_corners(const Overlay& o) const;
};

rt::Result<World> load_world(const std::string& path);

}  // namespace sim
