// navmap export --png, the contact sheet, run as the operator runs it on a
// map this test writes: the PNG decodes at the layout's size, every key
// scene has a non-blank tile in its sequence's row with its markers and
// caption drawn, locations are framed and places named.
#include <doctest/doctest.h>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "contact_sheet.hpp"
#include "map_fixtures.hpp"
#include "map_store/map_file.hpp"
#include "tool_run.hpp"

namespace {

using fixtures::TempDir;
using mapstore::RecordType;

using testutil::Run;

Run run_navmap(const std::vector<std::string>& args) { return testutil::run_tool("navmap", args); }

template <typename Encode>
void put(mapstore::MapFile& f, RecordType type, Encode&& encode) {
  REQUIRE(f.append(type, mapstore::encoded(encode)).ok());
}

// Sequence 1 = (1, 2, 3, 4) split at 2 into (1, 2) and 2 = (2, 3, 4); a
// second run, sequence 3 = (5, 6), converges on 4 from 6 (location 1) and
// diverged at 2 (location 2); place "lab" at 4. Key scene 5 has no thumbnail.
std::string write_map(const TempDir& dir) {
  const std::string path = dir.file("route.navmap");
  mapstore::MapFile f;
  REQUIRE(mapstore::MapFile::create(path, f).ok());
  for (uint32_t id = 1; id <= 6; ++id) {
    auto k = fixtures::sample_key_scene(id, id <= 4 ? 1 : 3);
    if (id == 5) k.thumbnail = {};
    // Spread over a 640 x 480 image as a teach run finds them: point
    // markers as 21 px squares on a grid, the rectangle a poster.
    for (std::size_t i = 0; i < k.markers.size(); ++i) {
      auto& m = k.markers[i];
      const float x = 60.0f + 120.0f * static_cast<float>(i % 5), y = 60.0f + 150.0f * static_cast<float>(i / 5);
      const float h = m.kind == mapstore::MarkerKind::Rectangle ? 40.0f : 10.5f;
      m.corners = {{{x - h, y - h}, {x + h, y - h}, {x + h, y + h}, {x - h, y + h}}};
    }
    const auto trail = id == 1 || id == 5 ? mapstore::Trail{} : fixtures::sample_trail(id);
    put(f, RecordType::KeyScene, [&](std::span<uint8_t> o) { return mapstore::encode_key_scene(o, k, true, trail); });
  }
  put(f, RecordType::Split, [](std::span<uint8_t> o) { return mapstore::encode_split(o, 1, 1, 2); });
  put(f, RecordType::Location, [](std::span<uint8_t> o) {
    return mapstore::encode_location(o, {1, mapstore::LocationKind::Convergence, {4, 6}});
  });
  put(f, RecordType::Location, [](std::span<uint8_t> o) {
    return mapstore::encode_location(o, {2, mapstore::LocationKind::Divergence, {2}});
  });
  put(f, RecordType::Place, [](std::span<uint8_t> o) { return mapstore::encode_place(o, {"lab", 4}); });
  REQUIRE(f.seal().ok());
  return path;
}

int count_in(const cv::Mat& img, cv::Scalar lo, cv::Scalar hi) {
  cv::Mat in;
  cv::inRange(img, lo, hi, in);
  return cv::countNonZero(in);
}

}  // namespace

TEST_CASE("navmap export --png: a contact sheet with one readable tile per key scene in each sequence's row") {
  TempDir dir;
  const std::string path = write_map(dir);
  const std::string png = dir.file("sheet.png");
  const Run r = run_navmap({"export", "--png", path, png});
  REQUIRE_MESSAGE(r.code == 0, r.err);
  const cv::Mat img = cv::imread(png, cv::IMREAD_COLOR);
  REQUIRE(!img.empty());
  // The tool drew the library's layout.
  mapstore::Map map;
  mapstore::ReadReport report;
  REQUIRE(mapstore::read_map(path, map, report).ok());
  const navmap::ContactSheet sheet = navmap::contact_sheet(map, {});
  CHECK(img.size() == sheet.image.size());
  CHECK(r.out == png + ": " + std::to_string(img.cols) + " x " + std::to_string(img.rows) + ", 7 tiles\n");
  // Rows (1, 2), (2, 3, 4), (5, 6): key scene 2 is in two sequences.
  REQUIRE(sheet.tiles.size() == 7);
  std::vector<std::pair<uint32_t, uint32_t>> order;
  for (const auto& t : sheet.tiles) order.emplace_back(t.sequence, t.key_scene);
  CHECK(order == std::vector<std::pair<uint32_t, uint32_t>>{{1, 1}, {1, 2}, {2, 2}, {2, 3}, {2, 4}, {3, 5}, {3, 6}});
  CHECK(sheet.tiles[0].image.y == sheet.tiles[1].image.y);
  CHECK(sheet.tiles[2].image.y > sheet.tiles[1].image.y + sheet.tiles[1].tile.height);
  CHECK(sheet.tiles[2].image.x == sheet.tiles[0].image.x);
  CHECK(sheet.tiles[0].image.size() == cv::Size(256, 192));  // 64 x 48 thumbnails, 4x
  CHECK(img.cols >= 3 * 256);

  for (const auto& t : sheet.tiles) {
    INFO("key scene " << t.key_scene << " of sequence " << t.sequence);
    REQUIRE((t.tile & cv::Rect(0, 0, img.cols, img.rows)) == t.tile);
    cv::Scalar mean, sd;
    cv::meanStdDev(img(t.image), mean, sd);
    if (t.key_scene == 5) {
      CHECK(mean[0] == doctest::Approx(200).epsilon(0.1));  // the "no thumbnail" grey
    } else {
      CHECK(sd[0] > 20.0);  // the thumbnail's gradient is there
    }
    // The caption (id, sequence, reason, frame) in dark ink.
    const cv::Rect caption(t.tile.x, t.image.y + t.image.height, t.tile.width, t.tile.height - t.image.height);
    CHECK(count_in(img(caption), {0, 0, 0}, {140, 140, 140}) > 100);
    // Markers in their kinds' colours: SSD patches green, colour patches magenta.
    CHECK(count_in(img(t.image), {0, 150, 0}, {120, 255, 120}) > 8 * 20);
    CHECK(count_in(img(t.image), {180, 0, 180}, {255, 110, 255}) > 2 * 20);
  }
  // Locations frame their key scenes in their colour (L1 blue-ish, L2 red);
  // a key scene in none has the sheet's background there.
  auto frame_at = [&](std::size_t i) {
    const cv::Rect& im = sheet.tiles[i].image;
    return img.at<cv::Vec3b>(im.y + im.height / 2, im.x - 2);
  };
  CHECK(frame_at(4) == cv::Vec3b(200, 60, 0));  // key scene 4, L1
  CHECK(frame_at(6) == cv::Vec3b(200, 60, 0));  // key scene 6, L1
  CHECK(frame_at(1) == cv::Vec3b(0, 0, 200));   // key scene 2, L2, in both rows
  CHECK(frame_at(2) == cv::Vec3b(0, 0, 200));
  CHECK(frame_at(0) == cv::Vec3b(245, 245, 245));
  // The place's name on its key scene's tile, in the place colour, only there.
  for (std::size_t i = 0; i < sheet.tiles.size(); ++i) {
    const int n = count_in(img(sheet.tiles[i].tile), {0, 100, 220}, {10, 120, 240});
    if (sheet.tiles[i].key_scene == 4)
      CHECK(n > 50);
    else
      CHECK(n == 0);
  }

  // A long sequence wraps onto continuation rows at the same x.
  navmap::ContactSheetOptions narrow;
  narrow.tiles_per_row = 2;
  const navmap::ContactSheet wrapped = navmap::contact_sheet(map, narrow);
  REQUIRE(wrapped.tiles.size() == 7);
  CHECK(wrapped.tiles[4].image.y > wrapped.tiles[3].image.y);
  CHECK(wrapped.tiles[4].image.x == wrapped.tiles[2].image.x);
  CHECK(wrapped.image.cols < sheet.image.cols);
}

TEST_CASE("navmap export --png: a bad command line exits 2; an unwritable output or a missing map exits 1") {
  TempDir dir;
  const std::string path = write_map(dir);
  const std::string png = dir.file("sheet.png");
  CHECK(run_navmap({"export", "--png", path}).code == 2);
  CHECK(run_navmap({"export", "--dot", "--png", path, png}).code == 2);
  CHECK(run_navmap({"export", "--dot", path, png}).code == 2);
  const Run unwritable = run_navmap({"export", "--png", path, dir.file("no/such/dir/sheet.png")});
  CHECK(unwritable.code == 1);
  CHECK(unwritable.err.find("no/such/dir/sheet.png") != std::string::npos);
  CHECK(run_navmap({"export", "--png", dir.file("none.navmap"), png}).code == 1);
  // --camera gives the image size the corners are in: on a 1280-wide
  // camera every marker is half the size on its tile, so less is drawn.
  const std::string cam = dir.file("cam.yaml");
  {
    cv::FileStorage fs(cam, cv::FileStorage::WRITE);
    fs << "image_width" << 1280 << "image_height" << 960;
  }
  const Run wide = run_navmap({"export", "--png", path, png, "--camera", cam});
  REQUIRE_MESSAGE(wide.code == 0, wide.err);
  const cv::Mat wide_img = cv::imread(png);
  REQUIRE(run_navmap({"export", "--png", path, png}).code == 0);
  const cv::Mat plain_img = cv::imread(png);
  REQUIRE(wide_img.size() == plain_img.size());
  mapstore::Map map;
  mapstore::ReadReport report;
  REQUIRE(mapstore::read_map(path, map, report).ok());
  // The outlines' ink, without the labels (as many either way, placed where there is room).
  const auto outline_ink = [&](cv::Mat img, int image_width, int image_height) {
    navmap::ContactSheetOptions o;
    o.image_width = image_width;
    o.image_height = image_height;
    const navmap::SheetTile t = navmap::contact_sheet(map, o).tiles.at(0);
    for (const cv::Rect& label : t.labels) img(label & cv::Rect(0, 0, img.cols, img.rows)).setTo(cv::Scalar(0, 0, 0));
    return count_in(img(t.image), {0, 150, 0}, {120, 255, 120});
  };
  CHECK(outline_ink(wide_img.clone(), 1280, 960) < outline_ink(plain_img.clone(), 640, 480) * 3 / 4);
  CHECK(run_navmap({"export", "--png", path, png, "--camera", dir.file("none.yaml")}).code == 1);
}

TEST_CASE("navmap export --png: rows in the order the route was taught, captions name the row's sequence, marker labels clear of each other") {
  // Sequence 7 was taught first (key scenes 1, 2), then split at 2: its
  // second part is sequence 9 (2, 3); sequence 4 came from a second session
  // (4, 5). By id the rows would read 4, 7, 9.
  mapstore::Map map;
  for (uint32_t id = 1; id <= 5; ++id) {
    auto k = fixtures::sample_key_scene(id, id <= 3 ? 7 : 4);
    // Three of key scene 3's point markers crowd together, 12 px apart, as
    // texture makes them: labelled at their corners the labels would cover
    // each other.
    for (std::size_t i = 0; i < k.markers.size(); ++i) {
      auto& m = k.markers[i];
      const bool crowd = id == 3 && i < 3;
      const float x = crowd ? 300.0f + 12.0f * static_cast<float>(i) : 60.0f + 120.0f * static_cast<float>(i % 5);
      const float y = crowd ? 200.0f + 4.0f * static_cast<float>(i) : 60.0f + 150.0f * static_cast<float>(i / 5);
      const float h = m.kind == mapstore::MarkerKind::Rectangle ? 40.0f : 10.5f;
      m.corners = {{{x - h, y - h}, {x + h, y - h}, {x + h, y + h}, {x - h, y + h}}};
    }
    const bool first = id == 1 || id == 4;
    REQUIRE(map.add_key_scene(k, true, first ? mapstore::Trail{} : fixtures::sample_trail(id)).empty());
  }
  REQUIRE(map.split(7, 1, 9).empty());
  const navmap::ContactSheet sheet = navmap::contact_sheet(map, {});
  std::vector<std::pair<uint32_t, uint32_t>> order;
  for (const auto& t : sheet.tiles) order.emplace_back(t.sequence, t.key_scene);
  CHECK(order == std::vector<std::pair<uint32_t, uint32_t>>{{7, 1}, {7, 2}, {9, 2}, {9, 3}, {4, 4}, {4, 5}});
  // Key scene 2 reads "S7" in the first row and "S9" in the second (it was recorded in 7).
  const auto caption_ink = [&](std::size_t i) {
    const navmap::SheetTile& t = sheet.tiles[i];
    return cv::Mat(sheet.image(cv::Rect(t.tile.x, t.image.y + t.image.height, t.tile.width, 16)).clone());
  };
  CHECK(cv::norm(caption_ink(1), caption_ink(2), cv::NORM_L1) > 0);
  for (const auto& t : sheet.tiles) {
    INFO("key scene " << t.key_scene);
    REQUIRE(t.labels.size() == map.key_scene(t.key_scene)->markers.size());
    for (std::size_t a = 0; a < t.labels.size(); ++a) {
      CHECK((t.labels[a] & t.image) == t.labels[a]);
      for (std::size_t b = a + 1; b < t.labels.size(); ++b) {
        CAPTURE(a);
        CAPTURE(b);
        CHECK((t.labels[a] & t.labels[b]).area() == 0);
      }
    }
  }
}
