// The rectangle finder's detections on a few frames rendered by nomad-sim
// (the labelled set navbench rect scores, a few frames of it), on grey
// edges, on colour edges and in a window, against the detections stored
// below: a change meant only to make the finder faster must leave every one
// of them where it was. A change meant to change detections updates the
// table: on a mismatch the test prints the whole table as found.
#include <doctest/doctest.h>

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "labelled_set.hpp"
#include "pipeline/rectangle_finder.hpp"

namespace {

const std::string kWorlds = NAVD_SOURCE_DIR "/tools/nomad-sim/worlds/";

enum Pass { kGrey, kColour, kWindow };

struct Golden {
  int frame;
  Pass pass;
  bool colour_edges;
  std::array<float, 8> corners;  // TL, TR, BR, BL as x, y
};

// Not tied to this machine: the frames come from the renderer's OpenCV
// warps and blur, whose SIMD code is chosen at run time by the CPU, and
// another CPU or OpenCV release can move an edge pixel's grey by a level
// and a fitted corner by some hundredths of a pixel (0.01 px, the bar
// before, left no room for that). Still able to catch a change of the
// finder: a change of every edge point's gradient alone (the colour pass
// against the grey one on the same 27 quads in this table) moves 13 of them
// by more than this at some corner, and a detection gained or lost fails
// whatever the tolerance.
constexpr float kTolerancePx = 0.05f;

const std::vector<Golden> kGolden = {
    {0, kGrey, false, {534.228f, 191.524f, 568.483f, 183.740f, 568.533f, 245.646f, 534.438f, 244.876f}},
    {0, kColour, false, {534.282f, 191.510f, 568.483f, 183.740f, 568.539f, 245.644f, 534.456f, 244.877f}},
    {0, kWindow, false, {534.228f, 191.524f, 568.483f, 183.740f, 568.533f, 245.646f, 534.438f, 244.876f}},
    {1, kGrey, false, {378.823f, 104.865f, 405.896f, 79.068f, 406.584f, 227.965f, 379.496f, 229.783f}},
    {1, kGrey, false, {62.686f, 186.931f, 82.128f, 192.638f, 81.721f, 234.699f, 62.530f, 234.363f}},
    {1, kColour, false, {378.817f, 104.865f, 405.900f, 79.074f, 406.582f, 227.967f, 379.473f, 229.779f}},
    {1, kColour, false, {62.778f, 186.956f, 82.080f, 192.624f, 81.563f, 234.698f, 62.466f, 234.363f}},
    {1, kWindow, false, {378.823f, 104.865f, 405.896f, 79.068f, 406.584f, 227.965f, 379.496f, 229.783f}},
    {1, kWindow, false, {378.823f, 104.865f, 405.896f, 79.068f, 406.584f, 227.965f, 379.496f, 229.783f}},
    {2, kGrey, false, {164.026f, 70.403f, 322.000f, 46.887f, 321.988f, 239.214f, 162.641f, 239.665f}},
    {2, kGrey, false, {172.249f, 79.028f, 311.289f, 59.627f, 311.260f, 227.901f, 171.073f, 229.187f}},
    {2, kColour, false, {164.079f, 70.400f, 322.000f, 46.879f, 321.987f, 239.204f, 162.613f, 239.670f}},
    {2, kColour, false, {172.239f, 79.025f, 311.294f, 59.634f, 311.255f, 227.891f, 171.092f, 229.196f}},
    {2, kWindow, false, {164.026f, 70.403f, 322.000f, 46.887f, 321.988f, 239.214f, 162.641f, 239.665f}},
    {2, kWindow, false, {172.249f, 79.028f, 311.289f, 59.627f, 311.260f, 227.901f, 171.073f, 229.187f}},
    {3, kGrey, false, {211.444f, 130.073f, 243.903f, 149.018f, 243.532f, 239.417f, 211.530f, 239.528f}},
    {3, kColour, false, {211.457f, 130.079f, 243.866f, 148.999f, 243.534f, 239.418f, 211.523f, 239.528f}},
    {3, kWindow, false, {211.444f, 130.073f, 243.903f, 149.018f, 243.532f, 239.417f, 211.530f, 239.528f}},
    {4, kGrey, false, {29.621f, 39.016f, 80.862f, 71.250f, 79.013f, 210.368f, 26.697f, 204.688f}},
    {4, kGrey, false, {509.056f, 174.915f, 545.491f, 160.668f, 545.672f, 246.674f, 509.882f, 245.399f}},
    {4, kGrey, false, {18.768f, 12.689f, 88.766f, 61.038f, 86.901f, 226.605f, 14.855f, 223.135f}},
    {4, kColour, false, {29.621f, 39.016f, 80.862f, 71.250f, 79.013f, 210.368f, 26.697f, 204.688f}},
    {4, kColour, false, {18.761f, 12.691f, 88.757f, 61.036f, 86.902f, 226.637f, 14.857f, 223.086f}},
    {4, kColour, false, {509.143f, 174.881f, 545.459f, 160.680f, 545.593f, 246.670f, 509.925f, 245.399f}},
    {4, kColour, false, {29.621f, 39.016f, 88.450f, 76.026f, 86.928f, 211.228f, 26.697f, 204.688f}},
    {4, kWindow, false, {509.056f, 174.915f, 545.491f, 160.668f, 545.672f, 246.674f, 509.882f, 245.399f}},
    {4, kWindow, false, {29.621f, 39.016f, 80.862f, 71.250f, 79.013f, 210.368f, 26.697f, 204.688f}},
    {4, kWindow, false, {18.768f, 12.689f, 88.766f, 61.038f, 86.901f, 226.605f, 14.855f, 223.135f}},
    {4, kWindow, false, {29.621f, 39.016f, 80.862f, 71.250f, 79.013f, 210.368f, 26.697f, 204.688f}},
    {4, kWindow, false, {18.768f, 12.689f, 88.766f, 61.038f, 86.901f, 226.605f, 14.855f, 223.135f}},
    {5, kGrey, false, {69.717f, 120.030f, 109.389f, 111.742f, 108.423f, 217.437f, 68.914f, 218.889f}},
    {5, kGrey, false, {63.359f, 110.446f, 117.456f, 98.082f, 116.414f, 229.357f, 62.103f, 230.156f}},
    {5, kGrey, false, {69.717f, 120.030f, 117.280f, 110.110f, 116.428f, 217.145f, 68.914f, 218.889f}},
    {5, kColour, false, {69.717f, 120.030f, 109.389f, 111.742f, 108.423f, 217.437f, 68.914f, 218.889f}},
    {5, kColour, false, {63.354f, 110.453f, 117.490f, 98.074f, 116.387f, 229.367f, 62.108f, 230.161f}},
    {5, kColour, false, {69.717f, 120.030f, 117.308f, 110.104f, 116.407f, 217.146f, 68.914f, 218.889f}},
    {5, kWindow, false, {69.717f, 120.030f, 109.389f, 111.742f, 108.423f, 217.437f, 68.914f, 218.889f}},
    {5, kWindow, false, {63.359f, 110.446f, 117.456f, 98.082f, 116.414f, 229.357f, 62.103f, 230.156f}},
    {5, kWindow, false, {69.717f, 120.030f, 117.280f, 110.110f, 116.428f, 217.145f, 68.914f, 218.889f}},
    {5, kWindow, false, {69.717f, 120.030f, 109.389f, 111.742f, 108.423f, 217.437f, 68.914f, 218.889f}},
    {5, kWindow, false, {63.359f, 110.446f, 117.456f, 98.082f, 116.414f, 229.357f, 62.103f, 230.156f}},
    {5, kWindow, false, {69.717f, 120.030f, 117.280f, 110.110f, 116.428f, 217.145f, 68.914f, 218.889f}},
    {6, kGrey, false, {557.926f, 213.057f, 609.316f, 212.177f, 609.296f, 248.499f, 557.977f, 248.499f}},
    {6, kGrey, false, {420.022f, 146.860f, 441.609f, 162.208f, 442.602f, 231.755f, 420.754f, 230.344f}},
    {6, kColour, false, {420.159f, 146.958f, 441.611f, 162.208f, 442.443f, 231.745f, 420.794f, 230.346f}},
    {6, kColour, false, {557.928f, 213.055f, 609.380f, 212.188f, 609.404f, 248.488f, 557.979f, 248.505f}},
    {6, kWindow, false, {420.022f, 146.860f, 441.609f, 162.208f, 442.602f, 231.755f, 420.754f, 230.344f}},
    {6, kWindow, false, {557.941f, 213.057f, 609.316f, 212.177f, 609.296f, 248.499f, 557.993f, 248.499f}},
    {7, kColour, false, {569.463f, 151.171f, 595.578f, 149.063f, 596.240f, 180.262f, 569.554f, 178.624f}},
    {8, kGrey, false, {21.261f, 146.244f, 71.534f, 159.867f, 70.914f, 239.487f, 20.486f, 239.514f}},
    {8, kColour, false, {21.261f, 146.244f, 71.536f, 159.866f, 70.912f, 239.487f, 20.487f, 239.515f}},
    {8, kWindow, false, {21.261f, 146.244f, 71.534f, 159.867f, 70.914f, 239.487f, 20.486f, 239.514f}},
    {9, kGrey, false, {132.651f, 103.818f, 337.883f, 85.445f, 338.623f, 256.699f, 132.010f, 254.681f}},
    {9, kColour, false, {132.653f, 103.811f, 337.882f, 85.458f, 338.625f, 256.699f, 132.006f, 254.681f}},
    {9, kWindow, false, {132.651f, 103.818f, 337.883f, 85.445f, 338.623f, 256.699f, 132.010f, 254.681f}},
    {10, kGrey, false, {405.087f, 150.827f, 426.799f, 167.664f, 426.617f, 246.031f, 405.247f, 247.603f}},
    {10, kGrey, false, {333.277f, 3.471f, 352.999f, 27.476f, 352.811f, 85.351f, 333.905f, 68.032f}},
    {10, kGrey, false, {405.087f, 150.827f, 437.340f, 175.863f, 437.658f, 245.217f, 405.247f, 247.603f}},
    {10, kColour, false, {405.155f, 150.881f, 426.677f, 167.569f, 426.584f, 246.034f, 405.296f, 247.599f}},
    {10, kColour, false, {333.292f, 3.368f, 352.878f, 27.538f, 353.165f, 85.592f, 333.903f, 68.156f}},
    {10, kColour, false, {405.155f, 150.881f, 437.431f, 175.933f, 437.527f, 245.229f, 405.296f, 247.599f}},
    {10, kWindow, false, {405.087f, 150.827f, 426.799f, 167.664f, 426.617f, 246.031f, 405.247f, 247.603f}},
    {10, kWindow, false, {405.087f, 150.827f, 437.340f, 175.863f, 437.658f, 245.217f, 405.247f, 247.603f}},
    {10, kWindow, false, {333.277f, 3.471f, 352.999f, 27.476f, 352.811f, 85.351f, 333.905f, 68.032f}},
    {11, kGrey, false, {174.509f, 197.043f, 236.482f, 197.864f, 236.518f, 243.478f, 174.508f, 243.487f}},
    {11, kGrey, false, {65.479f, 168.552f, 85.987f, 168.632f, 85.784f, 188.472f, 65.504f, 187.904f}},
    {11, kColour, false, {174.509f, 197.042f, 236.483f, 197.870f, 236.519f, 243.477f, 174.508f, 243.487f}},
    {11, kColour, false, {65.500f, 168.466f, 85.975f, 168.644f, 85.982f, 188.387f, 65.500f, 187.875f}},
    {11, kWindow, false, {174.509f, 197.043f, 236.482f, 197.864f, 236.518f, 243.478f, 174.508f, 243.487f}},
    {13, kGrey, false, {52.289f, 145.319f, 157.729f, 148.390f, 156.999f, 248.009f, 51.543f, 247.958f}},
    {13, kGrey, false, {68.342f, 160.987f, 142.078f, 162.819f, 141.765f, 232.773f, 67.769f, 232.650f}},
    {13, kColour, false, {52.288f, 145.332f, 157.733f, 148.402f, 157.000f, 248.009f, 51.536f, 247.966f}},
    {13, kColour, false, {68.224f, 160.983f, 142.077f, 162.831f, 141.759f, 232.787f, 67.837f, 232.569f}},
    {13, kColour, true, {547.420f, 152.894f, 623.298f, 134.576f, 624.045f, 226.360f, 547.434f, 228.649f}},
    {13, kWindow, false, {52.289f, 145.319f, 157.729f, 148.390f, 156.999f, 248.009f, 51.543f, 247.958f}},
    {13, kWindow, false, {68.342f, 160.987f, 142.078f, 162.819f, 141.765f, 232.773f, 67.769f, 232.650f}},
    {14, kGrey, false, {34.065f, 182.465f, 68.123f, 188.434f, 67.425f, 244.146f, 34.086f, 244.617f}},
    {14, kGrey, false, {34.031f, 191.677f, 62.769f, 195.977f, 63.028f, 235.532f, 34.046f, 235.401f}},
    {14, kGrey, false, {49.075f, 193.928f, 67.991f, 196.759f, 67.505f, 235.552f, 48.771f, 235.467f}},
    {14, kColour, false, {34.059f, 182.475f, 68.169f, 188.452f, 67.428f, 244.146f, 34.079f, 244.619f}},
    {14, kColour, true, {219.997f, 210.483f, 252.051f, 210.493f, 251.964f, 235.992f, 219.999f, 235.991f}},
    {14, kColour, true, {335.409f, 214.082f, 364.963f, 213.482f, 365.053f, 242.976f, 335.575f, 243.006f}},
    {14, kColour, true, {539.729f, 127.310f, 582.941f, 100.719f, 584.199f, 176.117f, 540.370f, 188.366f}},
    {14, kWindow, false, {34.065f, 182.465f, 68.123f, 188.434f, 67.425f, 244.146f, 34.086f, 244.617f}},
    {14, kWindow, false, {34.031f, 191.677f, 62.769f, 195.977f, 63.028f, 235.532f, 34.046f, 235.401f}},
    {14, kWindow, false, {49.075f, 193.928f, 67.991f, 196.759f, 67.505f, 235.552f, 48.771f, 235.467f}},
    {15, kColour, false, {192.710f, 119.705f, 312.629f, 120.678f, 312.227f, 213.006f, 192.001f, 213.007f}},
    {16, kGrey, false, {265.089f, 138.598f, 317.991f, 154.334f, 318.017f, 247.354f, 265.028f, 248.571f}},
    {16, kGrey, false, {274.588f, 157.381f, 317.995f, 168.129f, 318.013f, 233.205f, 274.084f, 232.387f}},
    {16, kColour, false, {265.085f, 138.609f, 317.994f, 154.344f, 318.014f, 247.351f, 265.024f, 248.582f}},
    {16, kColour, true, {542.478f, 192.613f, 600.304f, 190.502f, 600.984f, 233.511f, 542.481f, 233.469f}},
    {16, kColour, false, {274.484f, 157.353f, 317.996f, 168.174f, 318.010f, 233.195f, 274.160f, 232.353f}},
    {16, kWindow, false, {265.089f, 138.598f, 317.991f, 154.334f, 318.017f, 247.354f, 265.028f, 248.571f}},
    {16, kWindow, false, {274.588f, 157.381f, 317.995f, 168.129f, 318.013f, 233.205f, 274.084f, 232.387f}},
    {17, kGrey, false, {484.337f, 127.367f, 636.935f, 130.948f, 637.826f, 249.546f, 485.048f, 249.458f}},
    {17, kColour, false, {484.340f, 127.750f, 636.884f, 130.736f, 638.022f, 249.539f, 485.050f, 249.463f}},
};

// The frames: navbench rect's labelling over the route worlds that hold
// posters, door windows and texture, and the hall of colour signs.
std::vector<sim::LabelledFrame> frames() {
  sim::LabelledSetConfig lc;
  lc.frames_per_world = 6;
  lc.vertical_tolerance_deg = 90.0;
  lc.horizontal_tolerance_deg = 90.0;
  lc.min_contrast = 8.0;
  lc.min_colour_contrast = 40.0;
  lc.along_wall_fraction = 0.5;
  std::string error;
  auto set = sim::make_labelled_set({kWorlds + "corridor.yaml", kWorlds + "l_corner.yaml", kWorlds + "bench/signs_hall.yaml"},
                                    pipeline::CameraModel{}, lc, error);
  INFO(error);
  return set;
}

// Around a labelled rectangle, as a prediction with a margin of half its
// size would give (as navbench rect's windows).
cv::Rect window_around(const sim::LabelledRectangle& r) {
  const cv::Rect2d box = cv::boundingRect(std::vector<cv::Point2f>(r.corners.begin(), r.corners.end()));
  const double mx = box.width * 0.5 + 8, my = box.height * 0.5 + 8;
  return {cv::Point(static_cast<int>(box.x - mx), static_cast<int>(box.y - my)),
          cv::Point(static_cast<int>(box.br().x + mx), static_cast<int>(box.br().y + my))};
}

std::vector<Golden> detect(const std::vector<sim::LabelledFrame>& set) {
  const pipeline::CameraModel cam;
  pipeline::RectangleFinder finder;
  finder.set_calibration(cam.K, cam.dist, cv::Size(cam.width, cam.height));
  std::vector<Golden> out;
  for (std::size_t i = 0; i < set.size(); ++i) {
    const auto& f = set[i];
    const cv::Rect all(0, 0, f.grey.cols, f.grey.rows);
    auto keep = [&](Pass pass, const std::vector<pipeline::FoundRectangle>& found) {
      for (const auto& r : found) {
        Golden g{static_cast<int>(i), pass, r.colour_edges, {}};
        for (std::size_t k = 0; k < 4; ++k) {
          g.corners[2 * k] = r.corners[k].x;
          g.corners[2 * k + 1] = r.corners[k].y;
        }
        out.push_back(g);
      }
    };
    keep(kGrey, finder.find(f.grey));
    keep(kColour, finder.find(f.grey, f.colour, all));
    for (const auto& r : f.rectangles) keep(kWindow, finder.find(f.grey, window_around(r)));
  }
  return out;
}

bool same(const Golden& a, const Golden& b) {
  if (a.frame != b.frame || a.pass != b.pass || a.colour_edges != b.colour_edges) return false;
  for (std::size_t k = 0; k < 8; ++k)
    if (std::abs(a.corners[k] - b.corners[k]) > kTolerancePx) return false;
  return true;
}

std::string table(const std::vector<Golden>& found) {
  static const char* const kPass[] = {"kGrey", "kColour", "kWindow"};
  std::string s;
  char line[256];
  for (const auto& g : found) {
    std::snprintf(line, sizeof line, "    {%d, %s, %s, {%.3ff, %.3ff, %.3ff, %.3ff, %.3ff, %.3ff, %.3ff, %.3ff}},\n", g.frame,
                  kPass[g.pass], g.colour_edges ? "true" : "false", g.corners[0], g.corners[1], g.corners[2],
                  g.corners[3], g.corners[4], g.corners[5], g.corners[6], g.corners[7]);
    s += line;
  }
  return s;
}

}  // namespace

TEST_CASE("rectangles: the finder's detections on rendered frames are the stored ones (golden)") {
  const auto set = frames();
  REQUIRE(set.size() == 18);
  const auto found = detect(set);
  // Each stored detection found once, and nothing else: the order within a
  // frame's list is not a detection.
  std::vector<char> used(found.size(), 0);
  int missing = 0;
  for (const auto& g : kGolden) {
    bool hit = false;
    for (std::size_t i = 0; i < found.size() && !hit; ++i)
      if (!used[i] && same(g, found[i])) used[i] = 1, hit = true;
    missing += !hit;
  }
  const int extra = static_cast<int>(std::count(used.begin(), used.end(), 0));
  if (missing || extra) MESSAGE("detections as found now (kGolden):\n" << table(found));
  CHECK(kGolden.size() > 20);
  CHECK(missing == 0);
  CHECK(extra == 0);
}
