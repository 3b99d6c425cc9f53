// The contact sheet of navmap export --png: see contact_sheet.hpp.
#include "contact_sheet.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cstdio>

namespace navmap {
namespace {

constexpr int kMargin = 16;
constexpr int kHeaderHeight = 64;   // title and legend
constexpr int kRowLabelWidth = 72;  // "S12" to the left of each row
constexpr int kGap = 12;            // between tiles of a row
constexpr int kRowGap = 18;
constexpr int kCaptionLine = 15;
constexpr int kCaptionLines = 4;
constexpr int kFrame = 4;  // location frame around a tile
constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;
constexpr double kCaptionScale = 0.42;

const cv::Scalar kBackground(245, 245, 245);
const cv::Scalar kInk(30, 30, 30);
const cv::Scalar kFaint(120, 120, 120);
const cv::Scalar kPlaceInk(0, 110, 230);  // orange-red

// BGR per marker kind, readable over grey.
cv::Scalar marker_colour(mapstore::MarkerKind k) {
  switch (k) {
    case mapstore::MarkerKind::SsdPatch: return {40, 200, 40};
    case mapstore::MarkerKind::ColourPatch: return {220, 40, 220};
    case mapstore::MarkerKind::Rectangle: return {0, 170, 255};
  }
  return {255, 255, 255};
}

// "S12", "p7": appended, not `prefix + std::to_string(n)`, whose insert at
// the front GCC 12 reads as an overlapping copy (-Wrestrict).
std::string numbered(const char* prefix, uint32_t n) {
  std::string s = prefix;
  s += std::to_string(n);
  return s;
}

const char* marker_letter(mapstore::MarkerKind k) {
  switch (k) {
    case mapstore::MarkerKind::SsdPatch: return "p";
    case mapstore::MarkerKind::ColourPatch: return "c";
    case mapstore::MarkerKind::Rectangle: return "r";
  }
  return "?";
}

// Distinct frame colours for locations, cycled by id.
cv::Scalar location_colour(uint32_t id) {
  static const cv::Scalar palette[] = {{200, 60, 0},  {0, 0, 200},   {0, 150, 0},  {160, 0, 160},
                                       {0, 140, 200}, {120, 90, 40}, {200, 0, 90}, {90, 90, 0}};
  return palette[(id - 1) % (sizeof palette / sizeof palette[0])];
}

struct Row {
  uint32_t sequence = 0;
  bool continuation = false;
  std::vector<uint32_t> key_scenes;
};

std::vector<Row> rows_of(const mapstore::Map& map, int per_row) {
  std::vector<Row> rows;
  auto add = [&](uint32_t seq, const std::vector<uint32_t>& ks) {
    for (std::size_t i = 0; i < ks.size(); i += static_cast<std::size_t>(per_row)) {
      Row r{seq, i > 0, {}};
      r.key_scenes.assign(ks.begin() + static_cast<std::ptrdiff_t>(i),
                          ks.begin() + static_cast<std::ptrdiff_t>(std::min(ks.size(), i + per_row)));
      rows.push_back(std::move(r));
    }
  };
  std::vector<uint32_t> loose;
  for (const auto& k : map.key_scenes) {
    bool held = false;
    for (const auto& s : map.sequences)
      held = held || std::find(s.key_scenes.begin(), s.key_scenes.end(), k.id) != s.key_scenes.end();
    if (!held) loose.push_back(k.id);
  }
  // In the order the route was taught: by each sequence's first key scene
  // (a split's second part, the later id, carries on from its first part,
  // and a later session's sequences come after the first's).
  std::vector<const mapstore::Sequence*> taught;
  for (const auto& s : map.sequences) taught.push_back(&s);
  const auto first = [](const mapstore::Sequence* s) { return s->key_scenes.empty() ? UINT32_MAX : s->key_scenes.front(); };
  std::sort(taught.begin(), taught.end(), [&](auto* a, auto* b) {
    return first(a) != first(b) ? first(a) < first(b) : a->id < b->id;
  });
  for (const auto* s : taught) add(s->id, s->key_scenes);
  add(0, loose);
  return rows;
}

void text(cv::Mat& img, const std::string& s, cv::Point at, const cv::Scalar& colour, double scale = kCaptionScale,
          int thickness = 1) {
  cv::putText(img, s, at, kFont, scale, colour, thickness, cv::LINE_AA);
}

constexpr double kLabelScale = 0.36;

// Where a label drawn at `at` (its baseline's left end) lands, kept inside `clip`.
cv::Rect label_box(const std::string& s, cv::Point at, const cv::Rect& clip) {
  int base = 0;
  const cv::Size sz = cv::getTextSize(s, kFont, kLabelScale, 1, &base);
  at.x = std::clamp(at.x, clip.x + 1, clip.x + clip.width - sz.width - 2);
  at.y = std::clamp(at.y, clip.y + sz.height + 2, clip.y + clip.height - base - 1);
  return cv::Rect(at.x - 1, at.y - sz.height - 1, sz.width + 2, sz.height + base + 2);
}

// A marker's label with a light box behind it, so it reads over any
// thumbnail: above the marker's top-left corner, else below its box, to its
// right, to its left, or a line or two further above or below, the first
// place no label of the tile already covers (markers crowd where texture
// does); where none is free, above the corner.
void marker_label(cv::Mat& img, const std::string& s, const cv::Rect& marker, const cv::Scalar& colour,
                  const cv::Rect& clip, std::vector<cv::Rect>& taken) {
  int base = 0;
  const cv::Size sz = cv::getTextSize(s, kFont, kLabelScale, 1, &base);
  const int line = sz.height + base + 3;
  const cv::Point tries[] = {{marker.x + 1, marker.y - 2},
                             {marker.x + 1, marker.y + marker.height + sz.height + 2},
                             {marker.x + marker.width + 2, marker.y + sz.height},
                             {marker.x - sz.width - 3, marker.y + sz.height},
                             {marker.x + 1, marker.y - 2 - line},
                             {marker.x + 1, marker.y + marker.height + sz.height + 2 + line},
                             {marker.x + 1, marker.y - 2 - 2 * line},
                             {marker.x + 1, marker.y + marker.height + sz.height + 2 + 2 * line}};
  cv::Rect box = label_box(s, tries[0], clip);
  for (const cv::Point& at : tries) {
    const cv::Rect b = label_box(s, at, clip);
    if (std::none_of(taken.begin(), taken.end(), [&b](const cv::Rect& t) { return (t & b).area() > 0; })) {
      box = b;
      break;
    }
  }
  taken.push_back(box);
  cv::rectangle(img, box & clip, cv::Scalar(255, 255, 255), cv::FILLED);
  cv::putText(img, s, {box.x + 1, box.y + box.height - base - 1}, kFont, kLabelScale, colour, 1, cv::LINE_AA);
}

std::string frame_name(const mapstore::KeyScene& k) {
  return k.frame.file.empty() ? "frame #" + std::to_string(k.frame.seq) : k.frame.file;
}

void draw_tile(cv::Mat& sheet, const mapstore::Map& map, const mapstore::KeyScene& k, SheetTile& t,
               const ContactSheetOptions& o) {
  const cv::Rect& im = t.image;
  cv::Mat view = sheet(im);
  if (k.thumbnail.width > 0 && k.thumbnail.height > 0 &&
      k.thumbnail.pixels.size() == static_cast<std::size_t>(k.thumbnail.width) * k.thumbnail.height) {
    const cv::Mat grey(k.thumbnail.height, k.thumbnail.width, CV_8UC1, const_cast<uint8_t*>(k.thumbnail.pixels.data()));
    cv::Mat scaled, bgr;
    cv::resize(grey, scaled, im.size(), 0, 0, cv::INTER_CUBIC);
    cv::cvtColor(scaled, bgr, cv::COLOR_GRAY2BGR);
    bgr.copyTo(view);
  } else {
    view.setTo(cv::Scalar(200, 200, 200));
    text(sheet, "no thumbnail", {im.x + 8, im.y + im.height / 2}, kFaint);
  }
  // Markers: corners are full-image pixels.
  const double sx = static_cast<double>(im.width) / o.image_width;
  const double sy = static_cast<double>(im.height) / o.image_height;
  // Every outline first, then the labels, so that no outline crosses a label.
  std::vector<cv::Rect> boxes;
  for (const auto& m : k.markers) {
    std::vector<cv::Point> quad;
    for (const auto& c : m.corners)
      quad.emplace_back(cvRound(im.x + c.x * sx), cvRound(im.y + c.y * sy));
    const cv::Scalar col = marker_colour(m.kind);
    cv::polylines(sheet, quad, true, col, m.kind == mapstore::MarkerKind::Rectangle ? 2 : 1, cv::LINE_AA);
    if (m.depth.known) cv::circle(sheet, (quad[0] + quad[2]) / 2, 2, col, cv::FILLED, cv::LINE_AA);
    boxes.push_back(cv::boundingRect(quad));
  }
  for (std::size_t i = 0; i < k.markers.size(); ++i) {
    const auto& m = k.markers[i];
    marker_label(sheet, numbered(marker_letter(m.kind), m.id), boxes[i], marker_colour(m.kind), im, t.labels);
  }
  // Caption: the row's sequence (a key scene recorded before a split sits
  // in the part its row shows).
  const int y0 = im.y + im.height + kCaptionLine - 2;
  char line[160];
  const std::string seq = t.sequence == 0 ? "no sequence" : numbered("S", t.sequence);
  std::snprintf(line, sizeof line, "k%u  %s  %s%s", k.id, seq.c_str(), mapstore::name(k.reason),
                k.servoable ? "" : "  (not servoable)");
  text(sheet, line, {im.x, y0}, kInk, kCaptionScale, 1);
  std::snprintf(line, sizeof line, "%s  %zu marker%s", frame_name(k).c_str(), k.markers.size(),
                k.markers.size() == 1 ? "" : "s");
  text(sheet, line, {im.x, y0 + kCaptionLine}, kFaint);
  // Locations: a coloured frame and its name; places: the MARK name.
  std::string where;
  int frames = 0;
  for (const auto& l : map.locations) {
    if (std::find(l.key_scenes.begin(), l.key_scenes.end(), k.id) == l.key_scenes.end()) continue;
    const int w = kFrame / 2 + kFrame * frames++;  // nested when in two locations
    cv::rectangle(sheet, cv::Rect(im.x - w, im.y - w, im.width + 2 * w, im.height + 2 * w), location_colour(l.id),
                  kFrame);
    // Name the key scenes it joins this one to, so the junction reads from
    // either tile.
    where += (where.empty() ? "" : ", ") + std::string("L") + std::to_string(l.id) + " " + mapstore::name(l.kind);
    int others = 0;
    for (uint32_t id : l.key_scenes) {
      if (id == k.id) continue;
      where += others++ == 0 ? " with k" : ", k";
      where += std::to_string(id);
    }
  }
  int y = y0 + 2 * kCaptionLine;
  if (!where.empty()) {
    text(sheet, where, {im.x, y}, kInk);
    y += kCaptionLine;
  }
  for (const auto& p : map.places) {
    if (p.key_scene != k.id) continue;
    text(sheet, "MARK \"" + p.name + "\"", {im.x, y}, kPlaceInk, kCaptionScale, 2);
    // A flag in the thumbnail's corner, visible from afar.
    const cv::Point f(im.x + im.width - 14, im.y + 4);
    cv::line(sheet, f, f + cv::Point(0, 20), kPlaceInk, 2);
    cv::fillConvexPoly(sheet, std::vector<cv::Point>{f, f + cv::Point(10, 4), f + cv::Point(0, 9)}, kPlaceInk);
    y += kCaptionLine;
  }
}

}  // namespace

ContactSheet contact_sheet(const mapstore::Map& map, const ContactSheetOptions& o) {
  ContactSheet out;
  // Every tile shows its thumbnail at one width; the height follows the
  // camera's aspect (thumbnails are the whole image scaled down).
  const int tile_w = std::max(32, o.tile_width);
  const int image_h = std::max(1, static_cast<int>(std::lround(static_cast<double>(tile_w) * o.image_height /
                                                               std::max(1, o.image_width))));
  const int tile_h = image_h + kCaptionLines * kCaptionLine + 4;
  const std::vector<Row> rows = rows_of(map, std::max(1, o.tiles_per_row));
  std::size_t cols = 1;
  for (const auto& r : rows) cols = std::max(cols, r.key_scenes.size());
  const int pitch_x = tile_w + kGap + 2 * kFrame;
  const int pitch_y = tile_h + kRowGap + 2 * kFrame;
  const int width = 2 * kMargin + kRowLabelWidth + static_cast<int>(cols) * pitch_x;
  const int height = kHeaderHeight + kMargin + std::max<int>(1, static_cast<int>(rows.size())) * pitch_y;
  out.image.create(height, width, CV_8UC3);
  out.image.setTo(kBackground);

  char line[256];
  std::snprintf(line, sizeof line, "%s%s%zu key scenes, %zu sequences, %zu locations, %zu places", o.title.c_str(),
                o.title.empty() ? "" : ":  ", map.key_scenes.size(), map.sequences.size(), map.locations.size(),
                map.places.size());
  text(out.image, line, {kMargin, 24}, kInk, 0.6, 1);
  // Legend.
  int lx = kMargin;
  const int ly = 48;
  for (auto k : {mapstore::MarkerKind::SsdPatch, mapstore::MarkerKind::ColourPatch, mapstore::MarkerKind::Rectangle}) {
    cv::rectangle(out.image, cv::Rect(lx, ly - 10, 12, 12), marker_colour(k), 2);
    const std::string s = std::string(marker_letter(k)) + " = " + mapstore::name(k);
    text(out.image, s, {lx + 18, ly}, kInk);
    lx += 30 + cv::getTextSize(s, kFont, kCaptionScale, 1, nullptr).width;
  }
  text(out.image, "dot: depth known   frame: location   flag: place (MARK)", {lx, ly}, kFaint);
  if (map.key_scenes.empty()) text(out.image, "(empty map)", {kMargin, kHeaderHeight + 30}, kFaint, 0.6);

  for (std::size_t r = 0; r < rows.size(); ++r) {
    const Row& row = rows[r];
    const int y = kHeaderHeight + kMargin + static_cast<int>(r) * pitch_y + kFrame;
    std::string label = row.sequence == 0 ? "none" : numbered("S", row.sequence);
    text(out.image, label, {kMargin, y + 26}, row.continuation ? kFaint : kInk, 0.8, 2);
    if (row.continuation) text(out.image, "cont.", {kMargin, y + 46}, kFaint);
    for (std::size_t i = 0; i < row.key_scenes.size(); ++i) {
      const mapstore::KeyScene* k = map.key_scene(row.key_scenes[i]);
      if (k == nullptr) continue;
      SheetTile t;
      t.key_scene = k->id;
      t.sequence = row.sequence;
      const int x = kMargin + kRowLabelWidth + static_cast<int>(i) * pitch_x + kFrame;
      t.image = cv::Rect(x, y, tile_w, image_h);
      t.tile = cv::Rect(x, y, tile_w, tile_h);
      draw_tile(out.image, map, *k, t, o);
      // Arrows between consecutive tiles of a sequence: its direction.
      if (i + 1 < row.key_scenes.size())
        cv::arrowedLine(out.image, {x + tile_w + kFrame, y + image_h / 2},
                        {x + tile_w + kGap + kFrame, y + image_h / 2}, kFaint, 1, cv::LINE_AA, 0, 0.5);
      out.tiles.push_back(t);
    }
  }
  return out;
}

}  // namespace navmap
