// Finds images of real rectangles (door windows, posters, frames): two
// near-horizontal and two near-vertical edges of at least 20 px meeting at
// four corners, as the paper defines them, with sub-pixel corners from line
// fits and a confidence. Edges are classified from the image gradient,
// non-maximum suppressed, linked into straight chains, merged where collinear,
// and joined at L-shaped corners into quadrilaterals. A rectangle on a side
// wall seen by a level camera keeps its vertical sides vertical while its
// horizontal sides converge on the horizon: such sides are accepted at steeper
// slants when their two lines meet near the horizon on the side the rectangle
// recedes to. The direction tolerances apply to the fitted lines; the per-pixel
// test is loose. Works on the whole image or a window around a predicted
// position. Scratch buffers are sized to the image on its first call and
// kept, so windows of any size allocate nothing once warm.
#pragma once

#include <opencv2/core.hpp>

#include <array>
#include <cstdint>
#include <vector>

namespace pipeline {

struct RectangleFinderConfig {
  int min_side_px = 20;
  // Of the fitted line, after undistortion: vertical sides of a rectangle
  // on a wall stay vertical for a level camera; this covers a little tilt.
  double vertical_tolerance_deg = 10.0;
  double horizontal_tolerance_deg = 40.0;  // perspective of rectangles on side walls
  // Steeper horizontal sides, up to this, when both share a vanishing point
  // on the horizon (a rectangle on a wall receding from the camera).
  double oblique_horizontal_deg = 65.0;
  // How far from the horizon the vanishing point may be: this plus a
  // fraction of its distance from the rectangle (slope errors grow with it).
  double horizon_tolerance_px = 10.0;
  double horizon_tolerance_fraction = 0.05;
  double camera_tilt_deg = 0.0;  // positive: looking down (the horizon is above the image centre)
  // With a calibration the horizon's row is known, and every quad, not only
  // the steep ones, must be one wall plane's: the horizon crosses its two
  // vertical sides at the same fraction of their heights (a vertical line
  // keeps its depth for a level camera, so its image is affine in height).
  // This much error of a corner, in px, is allowed; a horizon this far off
  // (horizon_tolerance_px) matters only as far as the two sides' heights differ.
  double wall_plane_corner_px = 1.5;
  int edge_threshold = 40;                 // |Sobel 3x3| (4x the grey step of an ideal edge)
  double corner_gap_px = 12.0;              // how far a side's edge may stop short of its corner
  double min_coverage = 0.6;               // fraction of each side that must be edge
  // Parallel edges closer than this, of either sign, are one side: a frame's
  // two outlines, a border, a shadow. The side is the outermost of them that
  // is not far fainter (a quarter) than the strongest inside it, as a
  // shadow is.
  double frame_px = 8.0;
  // A frame wider than frame_px shows two outlines: a quad taking some sides
  // from the outer one and some from the inner one is dropped when the quad
  // with such a side moved out (by at most this fraction of the quad's size
  // across it) is found too, and not all its sides are an outer one's inner.
  double mixed_outline_fraction = 0.2;
  // A quad wholly inside another found one is a detail of that marker (a
  // window in a poster's photograph, a pattern's cells) and is dropped,
  // unless it is its inner outline: every side within
  // mixed_outline_fraction of the container's size of the container's side.
  bool drop_contents = true;
  // Two found quads sharing a whole side (within 2 px) are cells of a
  // pattern (a facade's windows in a photograph, a striped wall): both dropped.
  bool drop_cells = true;
  // A quad both of whose opposite sides run on past both its corners by more
  // than this fraction of their length is a band between two long lines (a
  // stripe between the ceiling's and the floor's edges), not a marker.
  double max_run_on_fraction = 0.5;
  // A marker's sides end at its corners (an L). An end of a side running on
  // past its corner by more than t_run_on_fraction of the side's length is a
  // T: the side is an edge of a longer structure (a stripe's edge ending on
  // a poster's top, the ceiling's edge over a stripe, a poster running on
  // into the image border). A quad with max_t_ends such ends or more (of
  // its eight) is dropped; 0 turns the rule off.
  double t_run_on_fraction = 0.25;
  int max_t_ends = 3;
  // Markers reported at most, the most confident first. As many quads with
  // T corners are kept beside them until the contents test has used them.
  int max_results = 64;
  // Quads considered at once: a grid of lines makes thousands (every pair
  // of lines each way); beyond this many the most confident are kept, so
  // memory and the pairwise tests stay bounded (the labelled set's frames
  // make at most 45).
  int max_candidates = 1024;
  // The assembly's work in one find, counted in pairings: each (top, left)
  // and (top, left, right) pairing of segments tried, and each bottom side
  // looked up for one. A grid of lines (a tiled ceiling, blinds, a
  // bookshelf) makes tens of millions; past this many the tops not yet tried
  // are left (stats() says how many). When the whole search could exceed
  // it, the tops are tried cheapest first, so a marker beside a grid, whose
  // top meets few corners, is still found. The labelled set's frames need at
  // most 9,027 (median 275; navbench rect: pairings_max), a 40x30 grid 13
  // million; with this budget that grid's whole find costs under 5 ms of
  // CPU, where the whole search cost 190 ms (review #3).
  long max_pairings = 200000;
};

struct FoundRectangle {
  std::array<cv::Point2f, 4> corners;  // TL, TR, BR, BL
  float confidence = 0.0f;             // 0..1: edge coverage and contrast
  bool dark_inside = true;
  float contrast = 0.0f;               // mean edge gradient / 4: grey-level step (or colour, on colour edges)
  // Found on the colour gradient with a side too faint in grey for the grey
  // finder: such a marker is tracked on colour edges too.
  bool colour_edges = false;
  float aspect() const;
  cv::Point2f centre() const;
};

class RectangleFinder {
 public:
  explicit RectangleFinder(RectangleFinderConfig config = {});
  // With the camera's calibration, edges are fitted as straight lines after
  // removing lens distortion (a straight edge near the image border is
  // curved in the raw image); corners are reported in raw image pixels.
  void set_calibration(const cv::Matx33d& camera_matrix, const cv::Vec<double, 5>& distortion, cv::Size image_size);
  // Whole image (CV_8UC1).
  const std::vector<FoundRectangle>& find(const cv::Mat& grey);
  // Only inside `window` (clipped to the image); corners in image coordinates.
  const std::vector<FoundRectangle>& find(const cv::Mat& grey, cv::Rect window);
  // On colour edges: each pixel's gradient is that of the colour channel of
  // `bgr` (CV_8UC3, the grey image's size) that steps most there, so a sign
  // as bright as its wall in grey has an outline. Grey outlines are found
  // too; each result says whether it needed colour (colour_edges).
  const std::vector<FoundRectangle>& find(const cv::Mat& grey, const cv::Mat& bgr, cv::Rect window);
  const RectangleFinderConfig& config() const { return config_; }
  // A raw pixel position undistorted as the finder does it: bilinear on a
  // coarse grid of exact undistortions (identity without a calibration).
  cv::Point2f undistort(float x, float y) const;

  // One straight edge chain, for diagnostics and tests.
  struct Segment {
    // Along-axis line: vertical segments x = a*y + b for y in [lo, hi];
    // horizontal ones y = a*x + b for x in [lo, hi].
    double a = 0.0, b = 0.0, lo = 0.0, hi = 0.0;
    int sign = 0;           // +1: grey rises along +x (vertical) or +y (horizontal)
    double strength = 0.0;  // mean |gradient|
    double grey_strength = 0.0;  // mean |grey gradient| (the same but on colour edges)
    // Strongest parallel edge within frame_px towards lower and higher s
    // (left and right of a vertical side, above and below a horizontal one).
    double partner_lo = 0.0, partner_hi = 0.0;
    // Nearest parallel edge beyond frame_px on either side (distance, px;
    // 0 for none): the other outline of a frame too wide to be one side.
    double outline_lo = 0.0, outline_hi = 0.0;
    // Least-squares sums of the chain's sub-pixel points (t along the axis,
    // s across it), kept so collinear pieces can be merged and refitted.
    double n = 0, st = 0, ss = 0, stt = 0, sts = 0, sss = 0, sg = 0, sgg = 0;
    double length() const { return hi - lo; }
    bool fit();  // a, b from the sums; false if the chain is not straight
    double at(double t) const { return a * t + b; }
  };
  // What the last find did, and where a bound cut it short.
  struct Stats {
    int vertical_segments = 0, horizontal_segments = 0;  // sides to assemble, after merging
    // Straight pieces past the lists' capacity (kMaxPieces each way before
    // merging, kMaxSides after: the shortest go).
    int segments_dropped = 0;
    int junctions_dropped = 0;  // corners past kMaxJunctions of one kind on one segment
    std::int64_t pairings = 0;  // the assembly's work (max_pairings)
    bool pairings_cut = false;  // the budget ran out
    int tops_untried = 0;       // horizontal segments whose pairings were not all tried
    int candidates = 0;         // quads kept for the duplicate tests (at most max_candidates)
    int candidates_displaced = 0;  // quads past max_candidates: they displaced or lost to the least confident
    int t_quads = 0;            // quads with T corners kept beside the markers (at most max_results)
  };
  const Stats& stats() const { return stats_; }
  const std::vector<Segment>& vertical_segments() const { return vertical_; }
  const std::vector<Segment>& horizontal_segments() const { return horizontal_; }

 private:
  // grey_primary: on colour edges, the grey gradient along the rows, else empty.
  void extract(const cv::Mat& primary, const cv::Mat& secondary, const cv::Mat& grey_primary, double tan_tol,
               bool transposed, cv::Point origin, std::vector<Segment>& out);
  void colour_gradient(const cv::Mat& bgr, cv::Rect window, cv::Mat& gx, cv::Mat& gy);
  bool on_wall_plane(const Segment& top, const Segment& bottom, const cv::Point2d (&q)[4]) const;
  bool horizon_consistent(const cv::Point2d (&q)[4]) const;
  void drop_mixed_outlines();
  void drop_contents();
  void merge(std::vector<Segment>& segs);
  void find_partners(std::vector<Segment>& segs) const;
  void assemble();
  cv::Point2f distort(const cv::Point2d& undistorted) const;
  void size_scratch(cv::Size image);

  RectangleFinderConfig config_;
  cv::Size sized_for_;
  // Image-sized (transposed for the t's); each call uses a view. The grey
  // gradient is in gx_, gy_, or in ggx_, ggy_ beside the colour one.
  cv::Mat gx_, gy_, gxt_, gyt_, ggx_, ggy_, ggyt_, greyt_;
  std::vector<Segment> vertical_, horizontal_;
  std::vector<FoundRectangle> results_;
  std::vector<short> colour_rows_;  // colour_gradient's sums and differences of one row
  std::vector<char> t_result_;  // beside results_ until drop_contents: a quad with T corners, not a marker
  std::vector<char> content_;
  // Each candidate quad before duplicates are dropped: its sides (indices
  // into vertical_ L, R and horizontal_ T, B), undistorted corners.
  struct Candidate {
    FoundRectangle found;
    std::array<int, 4> side;  // L, R, T, B
    std::array<cv::Point2d, 4> q;
    bool mixed = false;
    bool t_junctions = false;  // max_t_ends or more of its sides' ends run on past their corners
  };
  std::vector<Candidate> candidates_;
  void keep_candidate(const Candidate& c);
  struct Chain {
    int sign = 0;
    int last_row = -1;
    int count = 0;
    float last_s = 0, slope = 0;  // across-axis position (raw) and its change per row, to follow steep chains
  };
  // Small, so that a frame's tens of thousands of texture points stay in cache.
  struct EdgePoint {
    int chain;
    std::int16_t row, col;  // in the pass's (possibly transposed) window
    float sub;              // sub-pixel offset along the row
    std::int16_t mag, grey_mag;
  };
  // A point of a chain long enough to fit: along and across the axis,
  // absolute and undistorted.
  struct ChainPoint {
    float t, s, mag, grey_mag;
  };
  void split(const ChainPoint* p, int n, int sign, double tan_tol, std::vector<Segment>& out);
  void keep_longest(std::vector<Segment>& segs);
  std::vector<EdgePoint> points_;
  std::vector<ChainPoint> sorted_;
  std::vector<int> chain_start_, fill_;
  double horizon_y_ = 0.0;  // undistorted image row of the horizon
  bool calibrated_ = false;
  cv::Matx33d K_;
  cv::Vec<double, 5> dist_;
  cv::Size calibrated_size_;
  cv::Mat undistort_grid_;  // CV_32FC2: undistorted position of raw pixels on a coarse grid
  std::vector<char> dead_;
  std::vector<Chain> chains_;
  std::vector<int> prev_, prev2_, cur_;
  std::vector<unsigned char> candidate_;  // three rows: whether each pixel is an edge point
  std::vector<std::vector<int>> tl_of_h_, tr_of_h_, bl_of_v_, br_of_v_;
  std::vector<std::int64_t> br_mark_;  // per horizontal segment: the (left, right) pair whose bottom it may be
  std::vector<std::int64_t> top_cost_;  // per top: its pairings at most
  std::vector<int> top_order_;
  bool candidate_heap_ = false;  // candidates_ is a heap, least confident first (it reached max_candidates)
  Stats stats_;
};

}  // namespace pipeline
