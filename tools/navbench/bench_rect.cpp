// navbench rect: the rectangle finder on a labelled set rendered from the
// shipped worlds (ground-truth corners from the simulator), whole image and
// windowed around each true rectangle, beside the paper's figures and beside
// OpenCV's classic "squares" detector (thresholds and Canny, contours,
// approxPolyDP, convex quadrilaterals with near-right angles) on the same
// frames. The set labels every fully visible rectangle at any slant with a
// grey step of at least 8 levels, half the views along a wall, and is scored
// per class (facing, oblique, low contrast) with the detections that match no
// rectangle of the world counted as false; --paper-labels gives the old set
// (the paper's tolerances, a step of 15). The set also takes the bench hall
// of colour signs and thick frames (worlds/bench/signs_hall.yaml; without
// it: --route-worlds-only) and labels signs whose outline shows only in
// colour, their own class; the finder runs twice per frame, on grey edges
// and with the colour option (colour_* keys), and each window once more on
// the edges its marker's detection needed (window_chosen_*). With --images,
// also the detections in each given image.
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <time.h>

#include <algorithm>
#include <filesystem>
#include <cstdio>
#include <limits>
#include <memory>
#include <numbers>
#include <tuple>

#include "benches.hpp"
#include "labelled_set.hpp"
#include "line_grid.hpp"
#include "pipeline/rectangle_finder.hpp"
#include "rt/clock.hpp"
#include "rt/thread_policy.hpp"

namespace navbench {
namespace {

using Quad = std::array<cv::Point2f, 4>;

// OpenCV's squares sample, on one grey channel: the peer.
std::vector<Quad> opencv_squares(const cv::Mat& grey, double min_area) {
  std::vector<Quad> out;
  cv::Mat pyr, timg, g;
  cv::pyrDown(grey, pyr, cv::Size(grey.cols / 2, grey.rows / 2));
  cv::pyrUp(pyr, timg, grey.size());
  std::vector<std::vector<cv::Point>> contours;
  const int levels = 11;
  for (int l = 0; l < levels; ++l) {
    if (l == 0) {
      cv::Canny(timg, g, 0, 50, 5);
      cv::dilate(g, g, cv::Mat(), cv::Point(-1, -1));
    } else {
      g = timg >= (l + 1) * 255 / levels;
    }
    cv::findContours(g, contours, cv::RETR_LIST, cv::CHAIN_APPROX_SIMPLE);
    std::vector<cv::Point> approx;
    for (const auto& c : contours) {
      cv::approxPolyDP(c, approx, cv::arcLength(c, true) * 0.02, true);
      if (approx.size() != 4 || std::abs(cv::contourArea(approx)) < min_area || !cv::isContourConvex(approx)) continue;
      double max_cos = 0;
      for (int j = 2; j < 5; ++j) {
        // The sample's angle(pt1, pt2, pt0): cosine at vertex j-1 between
        // its two neighbours.
        const cv::Point2d p0 = approx[j - 1], p1 = approx[j % 4], p2 = approx[j - 2];
        const cv::Point2d d1 = p1 - p0, d2 = p2 - p0;
        max_cos = std::max(max_cos, std::abs(d1.dot(d2) / std::sqrt(d1.dot(d1) * d2.dot(d2) + 1e-10)));
      }
      if (max_cos < 0.3) out.push_back({cv::Point2f(approx[0]), cv::Point2f(approx[1]), cv::Point2f(approx[2]),
                                        cv::Point2f(approx[3])});
    }
  }
  return out;
}

// Largest distance from a true corner to the nearest detected corner.
double corner_error(const sim::LabelledRectangle& truth, const Quad& q) {
  double worst = 0;
  for (const auto& t : truth.corners) {
    double best = 1e9;
    for (const auto& c : q) best = std::min(best, std::hypot(c.x - t.x, c.y - t.y));
    worst = std::max(worst, best);
  }
  return worst;
}

constexpr double kMatchPx = 3.0;
constexpr double kLoosePx = 8.0;  // "found somewhere there", whatever the corner accuracy
constexpr double kLowContrast = 15.0;  // grey levels: the old set's floor
constexpr double kColourStep = 40.0;   // a colour sign's step in its strongest channel
// A false detection this close to a rectangle of the world mixes its
// outlines (a frame's outer edge with its inner one) rather than inventing one.
constexpr double kNearPx = 25.0;

constexpr double kNone = std::numeric_limits<double>::quiet_NaN();  // JSON null: a figure over an empty set

// The process's CPU time, every thread's: on a shared machine wall time also
// counts the time other processes held the core, and OpenCV runs parts of
// its squares on TBB's worker threads, which a thread's own clock misses.
int64_t cpu_ns() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<int64_t>(ts.tv_sec) * 1000000000 + ts.tv_nsec;
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? kNone : v[v.size() / 2];
}

// Recall and corner error over one set of labels.
struct Tally {
  int truths = 0, found = 0, found_loose = 0;
  double corner_err_sum = 0;
  void add(double best) {
    ++truths;
    if (best <= kMatchPx) {
      ++found;
      corner_err_sum += best;
    }
    found_loose += best <= kLoosePx;
  }
  double recall() const { return truths ? static_cast<double>(found) / truths : kNone; }
  double loose_recall() const { return truths ? static_cast<double>(found_loose) / truths : kNone; }
  double corner_err() const { return found ? corner_err_sum / found : kNone; }
};

enum Class { kFacing, kOblique, kFaint, kColour, kClasses };
const char* const kClassName[kClasses] = {"facing", "oblique", "low_contrast", "colour"};

// Colour signs with little grey contrast are their own class, whatever
// their slant; so are other faint outlines.
Class class_of(const sim::LabelledRectangle& r) {
  if (r.contrast < kLowContrast) return r.colour_contrast >= kColourStep ? kColour : kFaint;
  return r.facing ? kFacing : kOblique;
}

// What each whole-frame detection is. Each rectangle of the world (labelled
// or not) matches at most one detection, the closest within 8 px: a finder
// should report one quad per rectangle, so a second one near it is a false
// duplicate. The false ones are classed by where their corners fall.
enum Kind {
  kMatched,
  kDuplicate,   // within 8 px of a rectangle another detection matched
  kMixed,       // every corner within 25 px of one rectangle's: outlines of a frame mixed, an offset copy
  kAcross,      // corners on two rectangles: a quad formed across two objects
  kPartial,     // two or three corners on one rectangle's: a side shared, the rest elsewhere
  kInside,      // all corners inside one rectangle: a quad in a photograph or its content
  kOverlap,     // partly over a rectangle
  kBackground,  // on no rectangle: floor, ceiling, walls' texture
  kKinds
};
const char* const kKindName[kKinds] = {"matched", "duplicate", "mixed", "across", "partial", "inside", "overlap",
                                       "background"};

bool inside_quad(const sim::LabelledRectangle& r, const cv::Point2f& p) {
  std::vector<cv::Point2f> poly;
  for (const auto& c : r.corners) poly.emplace_back(static_cast<float>(c.x), static_cast<float>(c.y));
  return cv::pointPolygonTest(poly, p, false) >= 0;
}

std::vector<Kind> classify(const sim::LabelledFrame& f, const std::vector<Quad>& dets) {
  std::vector<const sim::LabelledRectangle*> world;
  for (const auto* list : {&f.rectangles, &f.unlabelled})
    for (const auto& t : *list) world.push_back(&t);
  std::vector<Kind> kind(dets.size(), kBackground);
  std::vector<std::tuple<double, std::size_t, std::size_t>> pairs;  // error, detection, rectangle
  for (std::size_t d = 0; d < dets.size(); ++d)
    for (std::size_t w = 0; w < world.size(); ++w) {
      const double e = corner_error(*world[w], dets[d]);
      if (e <= kLoosePx) pairs.emplace_back(e, d, w);
    }
  std::sort(pairs.begin(), pairs.end());
  std::vector<char> det_used(dets.size(), 0), world_used(world.size(), 0), near_one(dets.size(), 0);
  for (const auto& [e, d, w] : pairs) {
    near_one[d] = 1;
    if (det_used[d] || world_used[w]) continue;
    det_used[d] = world_used[w] = 1;
    kind[d] = kMatched;
  }
  for (std::size_t d = 0; d < dets.size(); ++d) {
    if (det_used[d]) continue;
    if (near_one[d]) {
      kind[d] = kDuplicate;
      continue;
    }
    double best = 1e9;
    int most_on_one = 0, rects_touched = 0, all_inside = 0, some_inside = 0;
    for (const auto* r : world) {
      best = std::min(best, corner_error(*r, dets[d]));
      int on = 0, in = 0;
      for (const auto& c : dets[d]) {
        bool near = false;
        for (const auto& t : r->corners) near = near || std::hypot(c.x - t.x, c.y - t.y) <= kLoosePx;
        on += near;
        in += inside_quad(*r, c);
      }
      most_on_one = std::max(most_on_one, on);
      rects_touched += on > 0;
      all_inside += in == 4;
      some_inside += in > 0;
    }
    if (best <= kNearPx) kind[d] = kMixed;
    else if (rects_touched >= 2) kind[d] = kAcross;
    else if (most_on_one >= 2) kind[d] = kPartial;
    else if (all_inside) kind[d] = kInside;
    else if (some_inside) kind[d] = kOverlap;
  }
  return kind;
}

struct Score {
  std::vector<double> ms, cpu_ms;
  Tally all, per_class[kClasses];
  int frames = 0, false_detections = 0;
  int kinds[kKinds] = {};
  void add(const std::vector<sim::LabelledRectangle>& truths_in, const std::vector<Quad>& dets, double t_ms) {
    ms.push_back(t_ms);
    for (const auto& t : truths_in) {
      double best = 1e9;
      for (const auto& d : dets) best = std::min(best, corner_error(t, d));
      all.add(best);
      per_class[class_of(t)].add(best);
    }
  }
  // Whole frames only: a detection matching no rectangle of the world,
  // labelled or not, is false; so is a second one on a matched rectangle.
  std::vector<Kind> add_false(const sim::LabelledFrame& f, const std::vector<Quad>& dets) {
    ++frames;
    const auto k = classify(f, dets);
    for (Kind x : k) {
      ++kinds[x];
      false_detections += x != kMatched;
    }
    return k;
  }
  double median_ms() const { return median(ms); }
  double cpu_median_ms() const { return median(cpu_ms); }
  double per_frame(int n) const { return frames ? static_cast<double>(n) / frames : kNone; }
  double false_per_frame() const { return per_frame(false_detections); }
  double false_near_per_frame() const { return per_frame(kinds[kDuplicate] + kinds[kMixed]); }
};

// --dump-false: each false whole-frame detection on grey edges as a line
// (world, frame, kind, corners) and the frame with them drawn (red) over
// the world's rectangles (green: labelled, yellow: not).
void dump_false(const std::string& dir, std::size_t index, const sim::LabelledFrame& f, const std::vector<Quad>& dets,
                const std::vector<Kind>& kind, std::FILE* list) {
  bool any = false;
  for (std::size_t d = 0; d < dets.size(); ++d) {
    if (kind[d] == kMatched) continue;
    any = true;
    std::fprintf(list, "%zu %s %s", index, f.world.c_str(), kKindName[kind[d]]);
    for (const auto& c : dets[d]) std::fprintf(list, " %.1f,%.1f", c.x, c.y);
    std::fprintf(list, "\n");
  }
  if (!any) return;
  cv::Mat img = f.colour.clone();
  auto draw = [&img](const auto& corners, const cv::Scalar& colour) {
    std::vector<cv::Point> poly;
    for (const auto& c : corners) poly.emplace_back(cvRound(c.x), cvRound(c.y));
    cv::polylines(img, poly, true, colour, 1, cv::LINE_AA);
  };
  for (const auto& r : f.unlabelled) draw(r.corners, cv::Scalar(0, 220, 220));
  for (const auto& r : f.rectangles) draw(r.corners, cv::Scalar(0, 200, 0));
  for (std::size_t d = 0; d < dets.size(); ++d)
    if (kind[d] != kMatched) {
      draw(dets[d], cv::Scalar(0, 0, 255));
      cv::putText(img, kKindName[kind[d]], cv::Point(cvRound(dets[d][0].x), cvRound(dets[d][0].y) - 2),
                  cv::FONT_HERSHEY_PLAIN, 0.8, cv::Scalar(0, 0, 255));
    }
  cv::imwrite(dir + "/" + std::to_string(index) + "_" + f.world + ".png", img);
}

// --dump-missed: each labelled rectangle the whole grey frame did not find
// within 3 px as a line (world, frame, name, class, slant of its steeper
// horizontal side, grey step, best corner error, corners) and the frame with
// it drawn (magenta) over every detection (red).
void dump_missed(const std::string& dir, std::size_t index, const sim::LabelledFrame& f, const std::vector<Quad>& dets,
                 std::FILE* list) {
  cv::Mat img;
  for (const auto& r : f.rectangles) {
    double best = 1e9;
    for (const auto& d : dets) best = std::min(best, corner_error(r, d));
    if (best <= kMatchPx) continue;
    double slant = 0;
    for (std::size_t i : {std::size_t{0}, std::size_t{2}}) {
      const cv::Point2d d = r.corners[i + 1] - r.corners[i];
      slant = std::max(slant, std::atan2(std::abs(d.y), std::abs(d.x)) * 180.0 / std::numbers::pi);
    }
    std::fprintf(list, "%zu %s %s %s slant %.1f step %.1f best %.1f", index, f.world.c_str(), r.name.c_str(),
                 kClassName[class_of(r)], slant, r.contrast, std::min(best, 999.0));
    for (const auto& c : r.corners) std::fprintf(list, " %.1f,%.1f", c.x, c.y);
    std::fprintf(list, "\n");
    if (img.empty()) {
      img = f.colour.clone();
      for (const auto& d : dets) {
        std::vector<cv::Point> poly;
        for (const auto& c : d) poly.emplace_back(cvRound(c.x), cvRound(c.y));
        cv::polylines(img, poly, true, cv::Scalar(0, 0, 255), 1, cv::LINE_AA);
      }
    }
    std::vector<cv::Point> poly;
    for (const auto& c : r.corners) poly.emplace_back(cvRound(c.x), cvRound(c.y));
    cv::polylines(img, poly, true, cv::Scalar(255, 0, 255), 1, cv::LINE_AA);
  }
  if (!img.empty()) cv::imwrite(dir + "/missed_" + std::to_string(index) + "_" + f.world + ".png", img);
}

// Whether the detection of `truth` among `found` (within 8 px) needed colour
// edges: the choice a tracker of that marker makes.
bool needs_colour(const sim::LabelledRectangle& truth, const std::vector<pipeline::FoundRectangle>& found) {
  double best = kLoosePx;
  bool colour = false;
  for (const auto& f : found) {
    const double e = corner_error(truth, f.corners);
    if (e <= best) best = e, colour = f.colour_edges;
  }
  return colour;
}

std::vector<Quad> quads(const std::vector<pipeline::FoundRectangle>& r) {
  std::vector<Quad> q;
  for (const auto& f : r) q.push_back(f.corners);
  return q;
}

struct Options {
  int frames = 20;
  std::vector<std::string> images;
  bool raw = false;
  bool paper_labels = false;
  bool route_worlds_only = false;
  std::string dump_false, dump_missed;
  uint64_t seed = sim::LabelledSetConfig{}.seed;
};

int run(const Options& opt, bool json) {
  const int per_world = opt.frames;
  rt::apply_thread_policy({"bench-rect", 0, 0});
  const std::string dir = NAVD_SOURCE_DIR "/tools/nomad-sim/worlds";
  std::vector<std::string> worlds;
  for (const auto& e : std::filesystem::directory_iterator(dir))
    if (e.path().extension() == ".yaml") worlds.push_back(e.path().string());
  std::sort(worlds.begin(), worlds.end());
  // The hall of colour signs and thick frames the route worlds lack.
  if (!opt.route_worlds_only) worlds.push_back(dir + "/bench/signs_hall.yaml");
  sim::LabelledSetConfig lc;
  lc.frames_per_world = per_world;
  lc.seed = opt.seed;
  if (!opt.paper_labels) {
    lc.vertical_tolerance_deg = 90.0;
    lc.horizontal_tolerance_deg = 90.0;
    lc.min_contrast = 8.0;
    lc.min_colour_contrast = kColourStep;
    // Borders the finder takes as one side with their outline are not
    // two rectangles (a margin of 2 px over its frame_px for the estimate).
    lc.min_inner_border_px = pipeline::RectangleFinderConfig{}.frame_px + 2.0;
    lc.along_wall_fraction = 0.5;
  }
  std::string error;
  const auto set = sim::make_labelled_set(worlds, pipeline::CameraModel{}, lc, error);
  if (set.empty()) {
    std::fprintf(stderr, "navbench rect: no labelled frames: %s\n", error.c_str());
    return 1;
  }
  pipeline::RectangleFinder finder;
  const pipeline::CameraModel cam;
  if (!opt.raw) finder.set_calibration(cam.K, cam.dist, cv::Size(cam.width, cam.height));
  // colour: the whole frame on colour edges; window_chosen: each window on
  // the edges its marker's whole-frame detection needed.
  Score whole, window, peer, colour, window_chosen;
  std::vector<pipeline::FoundRectangle> on_colour;
  // The assembly's work on each whole grey frame, and the frames its budget cut.
  std::vector<double> pairings;
  int frames_cut = 0;
  // A dump's list in its folder; no folder asked, no list.
  using List = std::unique_ptr<std::FILE, int (*)(std::FILE*)>;
  auto open_list = [](const std::string& folder, const char* name, List& list) {
    if (folder.empty()) return true;
    std::filesystem::create_directories(folder);
    list.reset(std::fopen((folder + "/" + name).c_str(), "w"));
    if (!list) std::fprintf(stderr, "navbench rect: cannot write in %s\n", folder.c_str());
    return list != nullptr;
  };
  List false_list(nullptr, &std::fclose), missed_list(nullptr, &std::fclose);
  if (!open_list(opt.dump_false, "false.txt", false_list) || !open_list(opt.dump_missed, "missed.txt", missed_list))
    return 1;
  for (std::size_t index = 0; index < set.size(); ++index) {
    const auto& f = set[index];
    int64_t t0 = rt::now_ns(), c0 = cpu_ns();
    const auto& found = finder.find(f.grey);
    const double ms = (rt::now_ns() - t0) / 1e6;
    whole.cpu_ms.push_back((cpu_ns() - c0) / 1e6);
    pairings.push_back(static_cast<double>(finder.stats().pairings));
    frames_cut += finder.stats().pairings_cut;
    whole.add(f.rectangles, quads(found), ms);
    const auto kinds = whole.add_false(f, quads(found));
    if (false_list) dump_false(opt.dump_false, index, f, quads(found), kinds, false_list.get());
    if (missed_list) dump_missed(opt.dump_missed, index, f, quads(found), missed_list.get());
    t0 = rt::now_ns(), c0 = cpu_ns();
    on_colour = finder.find(f.grey, f.colour, cv::Rect(0, 0, f.grey.cols, f.grey.rows));
    colour.cpu_ms.push_back((cpu_ns() - c0) / 1e6);
    colour.add(f.rectangles, quads(on_colour), (rt::now_ns() - t0) / 1e6);
    colour.add_false(f, quads(on_colour));
    t0 = rt::now_ns(), c0 = cpu_ns();
    const auto sq = opencv_squares(f.grey, 400.0);
    peer.cpu_ms.push_back((cpu_ns() - c0) / 1e6);
    peer.add(f.rectangles, sq, (rt::now_ns() - t0) / 1e6);
    peer.add_false(f, sq);
    // Windowed: a window around each true rectangle, as a prediction with
    // a margin of half its size would give.
    for (const auto& r : f.rectangles) {
      cv::Rect2d box = cv::boundingRect(std::vector<cv::Point2f>(r.corners.begin(), r.corners.end()));
      const double mx = box.width * 0.5 + 8, my = box.height * 0.5 + 8;
      const cv::Rect win(cv::Point(static_cast<int>(box.x - mx), static_cast<int>(box.y - my)),
                         cv::Point(static_cast<int>(box.br().x + mx), static_cast<int>(box.br().y + my)));
      t0 = rt::now_ns();
      const auto& w = finder.find(f.grey, win);
      window.add({r}, quads(w), (rt::now_ns() - t0) / 1e6);
      const bool use_colour = needs_colour(r, on_colour);
      t0 = rt::now_ns();
      const auto& wc = finder.find(f.grey, use_colour ? f.colour : cv::Mat(), win);
      window_chosen.add({r}, quads(wc), (rt::now_ns() - t0) / 1e6);
    }
  }
  // The grid, twice: the first find sizes nothing new (the frames did), the
  // second is timed.
  const cv::Mat grid = grid_of_lines(40, 30);
  (void)finder.find(grid);
  const int64_t grid_c0 = cpu_ns();
  const std::size_t grid_found = finder.find(grid).size();
  const double grid_cpu_ms = (cpu_ns() - grid_c0) / 1e6;
  const pipeline::RectangleFinder::Stats grid_stats = finder.stats();
  Report rep("rect: " + std::to_string(set.size()) + " rendered 640x480 frames, " + std::to_string(whole.all.truths) +
             " labelled rectangles (" + (opt.paper_labels ? "paper's tolerances, step >= 15" : "any slant, step >= 8") +
             "; match: every corner within " + std::to_string(static_cast<int>(kMatchPx)) + " px)");
  rep.add("median_ms", whole.median_ms(), "ms (whole image)");
  rep.add("recall", whole.all.recall());
  rep.add("corner_err_px", whole.all.corner_err(), "px (matched)");
  for (int c = 0; c < kClasses; ++c) {
    const std::string name = kClassName[c];
    rep.add("recall_" + name, whole.per_class[c].recall());
    rep.add("corner_err_" + name + "_px", whole.per_class[c].corner_err(), "px (matched)");
    rep.add("labelled_" + name, whole.per_class[c].truths);
  }
  rep.add("false_per_frame", whole.false_per_frame(), "(matching no rectangle of the world within 8 px)");
  rep.add("false_near_per_frame", whole.false_near_per_frame(),
          "(of which within 25 px of a rectangle: duplicates, mixed outlines)");
  for (int k = kDuplicate; k < kKinds; ++k)
    rep.add(std::string("false_") + kKindName[k] + "_per_frame", whole.per_frame(whole.kinds[k]));
  rep.add("pairings_max", pairings.empty() ? kNone : *std::max_element(pairings.begin(), pairings.end()),
          "(the assembly's work on a whole grey frame; budget " + std::to_string(finder.config().max_pairings) + ")");
  rep.add("pairings_median", median(pairings));
  rep.add("frames_cut", frames_cut, "(whole grey frames whose pairing budget ran out)");
  rep.add("grid_40x30_cpu_ms", grid_cpu_ms, "ms (a grid of 40 x 30 lines, whole image, process CPU time)");
  rep.add("grid_40x30_pairings", static_cast<double>(grid_stats.pairings));
  rep.add_bool("grid_40x30_cut", grid_stats.pairings_cut);
  rep.add("grid_40x30_tops_untried", grid_stats.tops_untried, "of " + std::to_string(grid_stats.horizontal_segments));
  rep.add("grid_40x30_found", static_cast<double>(grid_found), "(all false)");
  rep.add("window_median_ms", window.median_ms(), "ms (window around the prediction)");
  rep.add("window_recall", window.all.recall());
  // The colour option: the whole frame on colour edges, and each window on
  // the edges its marker needed.
  rep.add("colour_median_ms", colour.median_ms(), "ms (whole image, colour edges)");
  rep.add("colour_recall", colour.all.recall());
  for (int c = 0; c < kClasses; ++c) {
    rep.add(std::string("colour_recall_") + kClassName[c], colour.per_class[c].recall());
    rep.add(std::string("colour_corner_err_") + kClassName[c] + "_px", colour.per_class[c].corner_err(), "px (matched)");
  }
  rep.add("colour_false_per_frame", colour.false_per_frame());
  rep.add("colour_false_near_per_frame", colour.false_near_per_frame());
  rep.add("colour_speedup_vs_opencv", peer.median_ms() / std::max(1e-9, colour.median_ms()), "x");
  rep.add("window_chosen_median_ms", window_chosen.median_ms(), "ms (window, each marker's edges)");
  rep.add("window_chosen_recall", window_chosen.all.recall());
  for (int c = 0; c < kClasses; ++c)
    rep.add(std::string("window_chosen_recall_") + kClassName[c], window_chosen.per_class[c].recall());
  rep.add("opencv_median_ms", peer.median_ms(), "ms (OpenCV squares)");
  rep.add("opencv_recall", peer.all.recall());
  rep.add("opencv_corner_err_px", peer.all.corner_err(), "px");
  for (int c = 0; c < kClasses; ++c) rep.add(std::string("opencv_recall_") + kClassName[c], peer.per_class[c].recall());
  rep.add("opencv_false_per_frame", peer.false_per_frame());
  rep.add("opencv_false_duplicate_per_frame", peer.per_frame(peer.kinds[kDuplicate]));
  rep.add("recall_8px", whole.all.loose_recall());
  rep.add("opencv_recall_8px", peer.all.loose_recall());
  rep.add("speedup_vs_opencv", peer.median_ms() / std::max(1e-9, whole.median_ms()), "x");
  // The same in CPU time, which the machine's load moves less.
  rep.add("cpu_median_ms", whole.cpu_median_ms(), "ms (whole image, process CPU time)");
  rep.add("colour_cpu_median_ms", colour.cpu_median_ms(), "ms (whole image, colour edges, process CPU time)");
  rep.add("opencv_cpu_median_ms", peer.cpu_median_ms(), "ms (OpenCV squares, process CPU time: its TBB threads too)");
  rep.add("cpu_speedup_vs_opencv", peer.cpu_median_ms() / std::max(1e-9, whole.cpu_median_ms()), "x");
  rep.add("colour_cpu_speedup_vs_opencv", peer.cpu_median_ms() / std::max(1e-9, colour.cpu_median_ms()), "x");
  rep.add("paper_whole_image_mean_s", 29.0, "s (11 of 20 runs found within 60 s)");
  rep.add("paper_window_mean_s", 12.0, "s (300x300 window, 20 of 20)");
  rep.add("speedup_vs_paper_whole", 29000.0 / std::max(1e-9, whole.median_ms()), "x");
  rep.add("speedup_vs_paper_window", 12000.0 / std::max(1e-9, window.median_ms()), "x");
  rep.add("labelled_rectangles", whole.all.truths);
  rep.add("frames", static_cast<double>(set.size()));

  // Detections in given images, for people and for scripts.
  nlohmann::ordered_json images = nlohmann::ordered_json::array();
  for (const std::string& path : opt.images) {
    const cv::Mat img = cv::imread(path, cv::IMREAD_GRAYSCALE);
    pipeline::RectangleFinder plain;  // given images come without a calibration
    if (img.empty()) {
      std::fprintf(stderr, "navbench rect: %s: not a readable image\n", path.c_str());
      return 1;
    }
    const int64_t t0 = rt::now_ns();
    const auto found = plain.find(img);
    const double ms = (rt::now_ns() - t0) / 1e6;
    nlohmann::ordered_json rects = nlohmann::ordered_json::array();
    for (const auto& f : found) {
      nlohmann::ordered_json corners = nlohmann::ordered_json::array();
      for (const auto& c : f.corners) corners.push_back({c.x, c.y});
      rects.push_back({{"corners", corners}, {"confidence", f.confidence}});
    }
    images.push_back({{"path", path}, {"ms", ms}, {"rectangles", rects}});
    rep.note(path + ": " + std::to_string(found.size()) + " rectangles in " + std::to_string(ms) + " ms");
  }
  rep.add_json("images", std::move(images));
  rep.print(json);
  return 0;
}

}  // namespace

Runner add_rect(CLI::App& sub) {
  auto opt = std::make_shared<Options>();
  sub.add_option("--frames", opt->frames, "labelled frames per world (default 20)")->check(tools::whole_in(1, 100000));
  sub.add_option("--images", opt->images, "also report the detections in these images (PATH...)");
  sub.add_flag("--raw", opt->raw, "without the camera calibration");
  sub.add_flag("--route-worlds-only", opt->route_worlds_only,
               "only the three route worlds (without bench/signs_hall.yaml), as the set was before the colour class");
  sub.add_flag("--paper-labels", opt->paper_labels,
               "label only rectangles within the paper's tolerances with a grey step of 15 (the old set)");
  sub.add_option("--dump-false", opt->dump_false,
                 "write each false whole-frame detection (grey edges) to DIR/false.txt and its frame, drawn, to DIR");
  sub.add_option("--dump-missed", opt->dump_missed,
                 "write each labelled rectangle the whole grey frame missed to DIR/missed.txt and its frame, drawn, to DIR");
  sub.add_option("--seed", opt->seed, "another labelled set (default " + std::to_string(opt->seed) + ")")
      ->check(tools::whole_in(0, 4294967295));
  return [opt](bool json) { return run(*opt, json); };
}

}  // namespace navbench
