// navmap export --png: the contact sheet, a picture of a map an operator can
// read without tools. One row per sequence, in the order they were taught
// (long sequences wrap onto continuation rows), one tile per key scene in
// sequence order: its thumbnail scaled up, its markers drawn where the full
// image had them and labelled by kind and id (labels kept clear of each
// other), and a caption with its id, sequence, reason and source frame. Key
// scenes of a location share a coloured frame and name it; places (MARK) are
// named on their key scene's tile. A key scene that sits in two sequences
// (the split point of a junction) is drawn in both rows.
#pragma once

#include <opencv2/core.hpp>

#include <cstdint>
#include <string>
#include <vector>

#include "map_store/model.hpp"

namespace navmap {

struct ContactSheetOptions {
  // The camera image the markers' corners were measured in; the thumbnail
  // is that image scaled down, so corners scale by tile width / image_width.
  int image_width = 640;
  int image_height = 480;
  int tile_width = 256;       // the thumbnail's on-sheet width (64 px thumbnails: 4x)
  int tiles_per_row = 8;      // a longer sequence wraps onto continuation rows
  std::string title;          // first line of the sheet, e.g. the map's path
};

struct SheetTile {
  uint32_t key_scene = 0;
  uint32_t sequence = 0;   // 0: a key scene no sequence holds
  cv::Rect image;          // where the scaled thumbnail is on the sheet
  cv::Rect tile;           // thumbnail plus caption
  std::vector<cv::Rect> labels;  // where each marker's label was drawn, in the key scene's order
};

struct ContactSheet {
  cv::Mat image;  // CV_8UC3
  std::vector<SheetTile> tiles;
};

ContactSheet contact_sheet(const mapstore::Map& map, const ContactSheetOptions& options = {});

}  // namespace navmap
