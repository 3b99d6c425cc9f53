// make_labelled_set: see labelled_set.hpp.
#include "labelled_set.hpp"

#include <cmath>
#include <numbers>
#include <random>

#include <opencv2/imgproc.hpp>

#include "renderer.hpp"

namespace sim {
namespace {

// Angle of a side from the image axis it should follow, in degrees.
double slant_deg(cv::Point2d a, cv::Point2d b, bool vertical) {
  const cv::Point2d d = b - a;
  return std::atan2(vertical ? std::abs(d.x) : std::abs(d.y), vertical ? std::abs(d.y) : std::abs(d.x)) * 180.0 /
         std::numbers::pi;
}

// Whether every side is long enough and within the tolerances (TL, TR, BR, BL).
bool sides_within(const std::array<cv::Point2d, 4>& c, int min_side_px, double vertical_deg, double horizontal_deg) {
  for (int i = 0; i < 4; ++i)
    if (cv::norm(c[static_cast<std::size_t>((i + 1) % 4)] - c[static_cast<std::size_t>(i)]) < min_side_px) return false;
  return slant_deg(c[0], c[1], false) <= horizontal_deg && slant_deg(c[3], c[2], false) <= horizontal_deg &&
         slant_deg(c[0], c[3], true) <= vertical_deg && slant_deg(c[1], c[2], true) <= vertical_deg;
}

// Step across a side: mean |inside - outside| 3 px either side of the
// middle 60% of the side, in grey and in the channel of the colour image
// that steps most at each sample.
struct Step {
  double grey = 0.0, colour = 0.0;
};
Step side_contrast(const cv::Mat& grey, const cv::Mat& bgr, cv::Point2d a, cv::Point2d b, cv::Point2d centre) {
  const cv::Point2d d = b - a;
  cv::Point2d n(-d.y, d.x);
  n /= std::hypot(n.x, n.y);
  if ((centre - a).dot(n) < 0) n = -n;  // n points inside
  Step sum;
  int count = 0;
  for (int i = 0; i <= 10; ++i) {
    const cv::Point2d p = a + d * (0.2 + 0.06 * i);
    const cv::Point in(cvRound(p.x + 3 * n.x), cvRound(p.y + 3 * n.y)), out(cvRound(p.x - 3 * n.x), cvRound(p.y - 3 * n.y));
    if (!cv::Rect(0, 0, grey.cols, grey.rows).contains(in) || !cv::Rect(0, 0, grey.cols, grey.rows).contains(out)) continue;
    sum.grey += std::abs(grey.at<uchar>(in) - grey.at<uchar>(out));
    const cv::Vec3b ci = bgr.at<cv::Vec3b>(in), co = bgr.at<cv::Vec3b>(out);
    sum.colour += std::max({std::abs(ci[0] - co[0]), std::abs(ci[1] - co[1]), std::abs(ci[2] - co[2])});
    ++count;
  }
  return count ? Step{sum.grey / count, sum.colour / count} : Step{};
}

}  // namespace

std::vector<LabelledFrame> make_labelled_set(const std::vector<std::string>& worlds, const pipeline::CameraModel& camera,
                                             const LabelledSetConfig& config, std::string& error) {
  std::vector<LabelledFrame> out;
  std::mt19937_64 rng(config.seed);
  for (const std::string& file : worlds) {
    auto loaded = load_world(file);
    if (!loaded) {
      error = loaded.error().message;
      return {};
    }
    const World& world = *loaded;
    Renderer renderer(world, camera, config.supersample);
    double x0 = 1e9, y0 = 1e9, x1 = -1e9, y1 = -1e9;
    for (const auto& w : world.walls) {
      x0 = std::min({x0, w.a.x, w.b.x});
      x1 = std::max({x1, w.a.x, w.b.x});
      y0 = std::min({y0, w.a.y, w.b.y});
      y1 = std::max({y1, w.a.y, w.b.y});
    }
    std::uniform_real_distribution<double> ux(x0, x1), uy(y0, y1), uyaw(-std::numbers::pi, std::numbers::pi);
    std::uniform_real_distribution<double> u01(0.0, 1.0), near_wall(-15.0 * std::numbers::pi / 180.0,
                                                                    15.0 * std::numbers::pi / 180.0);
    std::uniform_int_distribution<std::size_t> any_wall(0, world.walls.size() - 1);
    int made = 0;
    for (int attempt = 0; attempt < config.frames_per_world * 200 && made < config.frames_per_world; ++attempt) {
      const double x = ux(rng), y = uy(rng);
      double yaw = uyaw(rng);
      // Drawn only when asked for, so the default set stays what it was.
      if (config.along_wall_fraction > 0 && u01(rng) < config.along_wall_fraction) {
        const Wall& w = world.walls[any_wall(rng)];
        yaw = std::atan2(w.dir.y, w.dir.x) + (u01(rng) < 0.5 ? 0.0 : std::numbers::pi) + near_wall(rng);
      }
      // Inside the building, clear of walls: every direction ends at a wall,
      // none closer than the robot's radius plus a margin.
      bool inside = true;
      for (int k = 0; k < 16 && inside; ++k) {
        const Hit h = renderer.cast(x, y, k * std::numbers::pi / 8);
        inside = h.wall >= 0 && h.t > 0.45;
      }
      if (!inside) continue;
      LabelledFrame f;
      f.world = world.name;
      f.pose = camera_pose(camera, x, y, yaw);
      for (const auto& o : world.overlays) {
        // Only the side of the wall the overlay is on shows it.
        const Wall& wall = world.walls[static_cast<std::size_t>(o.wall)];
        const double cx = f.pose.position[0] - wall.a.x, cy = f.pose.position[1] - wall.a.y;
        if ((wall.dir.x * cy - wall.dir.y * cx > 0 ? 1 : -1) != o.side) continue;
        for (int pass = 0; pass < 2; ++pass) {
          // Outer outline always; the inner one where a border frames
          // content: labelled when flat (door windows), whose edge is a real
          // edge, only listed when it is a photograph.
          if (pass == 1 && !(o.border_m > 0 && o.kind == OverlayKind::Rectangle && o.bgr.rows > 0)) continue;
          bool photograph = false;
          if (pass == 1) {
            const cv::Scalar sd = [&] {
              cv::Scalar m, s;
              cv::meanStdDev(o.gray(cv::Rect(o.gray.cols / 4, o.gray.rows / 4, o.gray.cols / 2, o.gray.rows / 2)), m, s);
              return s;
            }();
            photograph = sd[0] > 2.0;  // its edge depends on the picture: never labelled
          }
          const auto corners = pass == 0 ? world.corners(o) : world.inner_corners(o);
          LabelledRectangle r;
          r.name = o.name + (pass == 0 ? "" : ":inner");
          bool visible = true;
          for (int i = 0; i < 4 && visible; ++i) {
            const auto px = renderer.project(f.pose, corners[static_cast<std::size_t>(i)]);
            visible = px.has_value();
            if (visible) r.corners[static_cast<std::size_t>(i)] = *px;
          }
          if (!visible) continue;
          r.facing = sides_within(r.corners, config.min_side_px, config.facing_vertical_deg, config.facing_horizontal_deg);
          bool labelled = !photograph && sides_within(r.corners, config.min_side_px, config.vertical_tolerance_deg,
                                                      config.horizontal_tolerance_deg);
          if (pass == 1 && labelled && config.min_inner_border_px > 0) {
            // The border's width in the image: each inner side's middle from
            // the outer side's line.
            const auto outer = world.corners(o);
            std::array<cv::Point2d, 4> oc;
            for (int i = 0; i < 4 && labelled; ++i) {
              const auto px = renderer.project(f.pose, outer[static_cast<std::size_t>(i)]);
              labelled = px.has_value();
              if (labelled) oc[static_cast<std::size_t>(i)] = *px;
            }
            for (std::size_t i = 0; i < 4 && labelled; ++i) {
              const cv::Point2d a = oc[i], d = oc[(i + 1) % 4] - a;
              const cv::Point2d m = 0.5 * (r.corners[i] + r.corners[(i + 1) % 4]);
              labelled = std::abs(d.x * (m.y - a.y) - d.y * (m.x - a.x)) / std::hypot(d.x, d.y) >= config.min_inner_border_px;
            }
          }
          (labelled ? f.rectangles : f.unlabelled).push_back(r);
        }
      }
      if (f.rectangles.empty()) continue;
      f.colour.create(camera.height, camera.width, CV_8UC3);
      renderer.render(f.pose, f.colour);
      cv::cvtColor(f.colour, f.grey, cv::COLOR_BGR2GRAY);
      // A rectangle is labelled only where the image shows its outline: in
      // grey, or, when asked, in colour (a yellow sign on a pale wall has no
      // grey edge to find, but a colour one).
      std::vector<LabelledRectangle> seen;
      for (auto& r : f.rectangles) {
        const cv::Point2d centre = (r.corners[0] + r.corners[1] + r.corners[2] + r.corners[3]) * 0.25;
        Step weakest{1e9, 1e9};
        for (int i = 0; i < 4; ++i) {
          const Step s = side_contrast(f.grey, f.colour, r.corners[static_cast<std::size_t>(i)],
                                       r.corners[static_cast<std::size_t>((i + 1) % 4)], centre);
          weakest.grey = std::min(weakest.grey, s.grey);
          weakest.colour = std::min(weakest.colour, s.colour);
        }
        r.contrast = weakest.grey;
        r.colour_contrast = weakest.colour;
        const bool shown = weakest.grey >= config.min_contrast ||
                           (config.min_colour_contrast > 0 && weakest.colour >= config.min_colour_contrast);
        (shown ? seen : f.unlabelled).push_back(r);
      }
      f.rectangles.swap(seen);
      if (f.rectangles.empty()) continue;
      out.push_back(std::move(f));
      ++made;
    }
  }
  return out;
}

}  // namespace sim
